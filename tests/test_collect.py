"""collect: real PyBullet episodes through the writer, library and CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from typer.testing import CliRunner

from sgmorph.collect import RandomPolicy, collect
from sgmorph.morphology import design_id, get_morphology
from sgmorph.sim import MorphEnv
from sgmorph.store import Episode, Store, validate
from sgmorph_cli.app import app

CR3 = get_morphology("crawler", "cr3")


class CountingPolicy(RandomPolicy):
    """A random policy whose observe() hook reports how many episodes it has seen."""

    name = "counting"

    def __init__(self, num_nodes: int, seed: int) -> None:
        super().__init__(num_nodes, seed)
        self.seen: list[int] = []

    def observe(self, episode: Episode) -> dict[str, float]:
        self.seen.append(len(episode))
        return {"seen": float(len(self.seen))}


def test_collect_writes_real_episodes(tmp_path: Path) -> None:
    store = Store(tmp_path)
    design = CR3.design_space.sample(seed=4)
    events: list[dict] = []
    policy = CountingPolicy(CR3.dof, seed=0)
    result = collect(store, CR3, design, episodes=3, policy=policy, seed=7, progress=events.append,
                     flush_every=2, max_steps=25)
    assert result["episodes"] == 3 and result["design_id"] == design_id(design)
    assert [len(e["committed"]) for e in events] == [0, 2, 1] and [e["seen"] for e in events] == [1.0, 2.0, 3.0]
    assert len(list((tmp_path / "episodes").rglob("*.parquet"))) == 2
    rows = store.query("SELECT episode_id, seed, num_steps, policy, source, truncated, terminated FROM episodes "
                       "ORDER BY seed")
    assert [r["seed"] for r in rows] == [7, 8, 9] and sorted(result["episode_ids"]) == sorted(r["episode_id"] for r in rows)
    assert all(r["policy"] == "counting" and r["source"] == "sim" for r in rows)
    assert all(r["num_steps"] == 25 and r["truncated"] or r["terminated"] for r in rows)
    assert sum(policy.seen) == result["steps"] == sum(r["num_steps"] for r in rows)
    t = store.load_transitions("crawler", "cr3")
    assert t.obs_nodes.shape == (result["steps"], 3, 2)
    first = rows[0]["num_steps"]
    assert torch.equal(t.next_obs_global[: first - 1], t.obs_global[1:first])  # s' of step t is s of step t+1
    env = MorphEnv(CR3, design, max_steps=25)
    obs, _ = env.reset(seed=7)
    g, nodes = store.start_states("crawler", "cr3", design_ids=[design_id(design)])
    np.testing.assert_array_equal(g[0].numpy(), obs[:5])
    env.close()
    assert validate(store, strict=True).ok


def test_collect_is_repeatable_with_a_seed(tmp_path: Path) -> None:
    a, b = Store(tmp_path / "a"), Store(tmp_path / "b")
    for s in (a, b):
        collect(s, CR3, "random", episodes=2, policy=RandomPolicy(CR3.dof, seed=3), seed=3, max_steps=15)
    ta, tb = a.load_transitions("crawler", "cr3"), b.load_transitions("crawler", "cr3")
    assert torch.equal(ta.obs_nodes, tb.obs_nodes) and torch.equal(ta.action, tb.action)
    assert torch.equal(ta.design, tb.design)


def test_collect_cli(tmp_path: Path) -> None:
    runner = CliRunner()
    root = str(tmp_path / "store")
    design = ",".join(f"{v:.3f}" for v in CR3.design_space.sample(seed=1))
    res = runner.invoke(app, ["collect", "--env", "crawler", "--morphology", "cr3", "--design", design,
                              "--episodes", "2", "--seed", "0", "--max-steps", "12", "--store", root, "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["episodes"] == 2 and out["steps"] == 24 and len(out["episode_ids"]) == 2
    assert "committed 2 episodes" in res.stderr
    info = json.loads(runner.invoke(app, ["store", "info", "--json", "--store", root]).stdout)
    assert [(r["design_id"], r["episodes"]) for r in info] == [(out["design_id"], 2)]
    bad = runner.invoke(app, ["collect", "--env", "crawler", "--morphology", "cr3", "--design", "0.1,0.2",
                              "--episodes", "1", "--store", root])
    assert bad.exit_code == 1 and "design has 2 values" in bad.output
    unknown = runner.invoke(app, ["collect", "--env", "crawler", "--morphology", "cr3", "--policy", "expert",
                                  "--episodes", "1", "--store", root])
    assert unknown.exit_code == 2 and "--policy: must be one of random, sac, specialist, not 'expert'" in unknown.output
    assert Store(root).query("SELECT count(*) AS n FROM episodes") == [{"n": 2}]

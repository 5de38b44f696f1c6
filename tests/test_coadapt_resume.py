"""A co-adaptation run killed at any point continues from its store: same designs, every
planned episode exactly once, the recorded exploitation choice and checkpoints reused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sgmorph.coadapt import coadapt
from sgmorph.coadapt.plan import cycle_at, num_cycles, open_run
from sgmorph.nn.checkpoint import load_meta
from sgmorph.rl.models import model_folder
from sgmorph.store import Store
from tests.processes import kill_when

sys.path.insert(0, str(Path(__file__).parent))
from test_coadapt import MICRO, micro  # noqa: E402


class Stop(Exception):
    """Stands for a kill between two episodes."""


def stop_after(episodes: int):
    seen = {"n": 0}

    def progress(event: dict) -> None:
        if event["event"] == "episode":
            seen["n"] += 1
            if seen["n"] == episodes:
                raise Stop

    return progress


def check_complete(store: Store, spec, result: dict) -> None:
    """Every cycle has its planned episodes, each reset seed once, designs as planned."""
    assert result["designs_built"] == num_cycles(spec)
    rows = store.query("SELECT seed, design_id FROM episodes")
    seeds = [r["seed"] for r in rows]
    assert len(seeds) == len(set(seeds)) == sum(cycle_at(spec, i).episodes for i in range(num_cycles(spec)))
    for c in result["cycles"]:
        plan = cycle_at(spec, c["cycle"])
        assert c["episode_index"] == list(range(plan.episodes))
        if plan.design is not None:
            assert np.allclose(c["design"], plan.design)


def test_stopped_mid_cycle_resumes_without_duplicates(tmp_path: Path) -> None:
    spec = micro("sgmorph", episodes_per_design=3)
    with pytest.raises(Stop):  # 4 initial episodes, then the second of the exploitation cycle
        coadapt(tmp_path, spec, progress=stop_after(6), threads=1)
    store = open_run(tmp_path, spec)
    assert store.query("SELECT count(*) AS n FROM episodes")[0]["n"] == 6
    chosen = [r for r in store.query("SELECT * FROM proposals") if json.loads(r["extra"])["selected"]]
    assert len(chosen) == 1 and json.loads(chosen[0]["extra"])["cycle"] == 4

    result = coadapt(tmp_path, spec, threads=1)
    store.refresh()
    check_complete(store, spec, result)
    chosen_after = [r for r in store.query("SELECT * FROM proposals") if json.loads(r["extra"])["selected"]]
    assert len(chosen_after) == 1  # cycle 4 reused its recorded choice instead of running PSO again
    assert result["cycles"][4]["design_id"] == chosen[0]["design_id"]
    # the specialist of cycle 4 was resumed from its checkpoint, not distilled again
    did = chosen[0]["design_id"]
    metas = [load_meta(model_folder(store, r)) for r in store.models() if r["kind"] == "specialist" and r["design_id"] == did]
    assert sum("coadapt_cycle" not in m for m in metas) == 1
    assert {m.get("coadapt_episodes") for m in metas if "coadapt_cycle" in m} == {1, 2}


def test_rerun_of_a_finished_run_adds_nothing(tmp_path: Path) -> None:
    spec = micro("random")
    first = coadapt(tmp_path, spec, threads=1)
    again = coadapt(tmp_path, spec, threads=1)
    assert again["episodes"] == first["episodes"] and again["designs_built"] == first["designs_built"]


def test_sigkill_then_rerun_completes_the_run(tmp_path: Path) -> None:
    changes = {**MICRO, "episodes_per_design": 4, "max_steps": 25}
    spec = micro("no-transfer", episodes_per_design=4, max_steps=25)
    code = ("from sgmorph.coadapt import RunSpec, coadapt, make_scale\n"
            f"coadapt({str(tmp_path)!r}, RunSpec('halfcheetah', 'no-transfer', 'tiny', make_scale('tiny', **{changes!r}), 0, 0.0), threads=1)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "PYTHONUNBUFFERED": "1"})
    root = tmp_path / spec.run_id
    kill_when(proc, lambda: len(list((root / "episodes").rglob("*.parquet"))) >= 6, 180, "the run")
    killed_at = Store(root).query("SELECT count(*) AS n FROM episodes")[0]["n"]
    assert 6 <= killed_at < 12
    result = coadapt(tmp_path, spec, threads=1)
    check_complete(Store(root), spec, result)

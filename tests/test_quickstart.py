"""The README main job at a tiny size: collect → train → propose, rerunnable on the same store."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from sgmorph.quickstart import QuickstartPlan, initial_designs, run_quickstart
from sgmorph.store import Store
from sgmorph_cli.app import app

TINY = ["--designs-per-graph", "1", "--episodes", "1", "--iterations", "5", "--particles", "4", "--pso-iters", "2"]


def test_quickstart_cli_proposes_from_a_store_it_builds(runner: CliRunner, tmp_path: Path) -> None:
    root = tmp_path / "qs"
    result = runner.invoke(app, ["quickstart", "--store", str(root), "--top", "3", "--json", *TINY])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)
    assert [r["rank"] for r in rows[:3]] == [1, 2, 3]
    assert [r["score"] for r in rows[:3]] == sorted((r["score"] for r in rows[:3]), reverse=True)
    assert {r["env"] for r in rows} == {"halfcheetah"}
    store = Store(root)
    stored = {r["morphology"] for r in store.morphologies("halfcheetah")}
    assert stored == {"hc2", "hc3b", "hc3f", "hc4", "hc5b", "hc5f", "hc6"}
    assert len(store.models()) == 1 and store.query("SELECT count(*) AS n FROM proposals")[0]["n"] >= 3


def test_quickstart_rerun_reuses_stored_episodes(tmp_path: Path) -> None:
    plan = QuickstartPlan(designs_per_graph=1, episodes_per_design=1, iterations=3, top=2, particles=3, pso_iters=1)
    root = tmp_path / "qs"
    assert run_quickstart(Store(root), plan).family == "halfcheetah"
    episodes = Store(root).query("SELECT count(*) AS n FROM episodes")[0]["n"]
    assert episodes == len(initial_designs(plan))
    events: list[tuple[str, dict]] = []
    run_quickstart(Store(root), plan, lambda stage, e: events.append((stage, e)))
    assert all(e.get("skipped") for stage, e in events if stage == "collect")
    assert Store(root).query("SELECT count(*) AS n FROM episodes")[0]["n"] == episodes
    assert {stage for stage, _ in events} == {"collect", "train", "propose"}
    assert len(Store(root).models()) == 2

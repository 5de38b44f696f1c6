"""`report`: PNGs and a summary from co-adaptation run folders."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from sgmorph.coadapt import coadapt
from sgmorph.report.coadapt import ReportError, best_so_far, write_report
from sgmorph.report.summary import group_runs

sys.path.insert(0, str(Path(__file__).parent))
from test_coadapt import micro  # noqa: E402


def test_best_so_far_is_a_running_maximum() -> None:
    cycles = [{"best_return": v} for v in (0.2, 0.1, 0.5, 0.3)]
    assert np.array_equal(best_so_far(cycles), [0.2, 0.2, 0.5, 0.5])


def test_report_of_runs(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    for seed in (0, 1):
        coadapt(runs, micro("random", seed=seed), threads=1)
    out = tmp_path / "report"
    result = write_report(runs, out)
    names = sorted(Path(f).name for f in result["files"])
    assert names == ["best_so_far_halfcheetah.png", "episodes_halfcheetah_random.png",
                     "per_morphology_halfcheetah.png", "summary.md", "top3_halfcheetah.png"]
    for name in [n for n in names if n.endswith(".png")]:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    summary = (out / "summary.md").read_text()
    assert "| random | 2 (0,1) | 6/6 of 6 |" in summary
    best = max(c["best_return"] for r in result["runs"] for c in [r["best"]])
    assert f"{best:.3f}" in summary  # the top design of the method is listed

    # a run of another precision is its own curve, not a third seed of the same one
    coadapt(runs, replace(micro("random", seed=0), precision="float32"), threads=1)
    result = write_report(runs, out)
    names = sorted(Path(f).name for f in result["files"] if "episodes_" in f)
    assert names == ["episodes_halfcheetah_random-auto.png", "episodes_halfcheetah_random-float32.png"]
    summary = (out / "summary.md").read_text()
    assert "| random-auto | 2 (0,1) | 6/6 of 6 |" in summary and "| random-float32 | 1 (0) | 6 of 6 |" in summary


def test_runs_differing_only_in_seed_share_a_curve() -> None:
    def run(label: str, seed: int, scale: str = "small", precision: str = "auto", env: str = "halfcheetah") -> dict:
        return {"env": env, "label": label, "seed": seed, "scale": scale, "precision": precision}

    results = [run("sgmorph", 0), run("sgmorph", 1), run("random", 0), run("sgmorph", 0, scale="small~1a2b"),
               run("sgmorph", 0, scale="tiny", env="crawler")]
    groups = {name: [r["seed"] for r in rs] for name, rs in group_runs(results, "halfcheetah").items()}
    assert groups == {"sgmorph-small": [0, 1], "random-small": [0], "sgmorph-small~1a2b": [0]}
    assert list(group_runs(results, "crawler")) == ["sgmorph"]  # one setting there: the label alone


def test_report_without_runs_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="no co-adaptation runs"):
        write_report(tmp_path / "nothing", tmp_path / "out")


def test_report_compares_each_choice_with_what_it_achieved(tmp_path: Path) -> None:
    """Prospective calibration: the score recorded when an exploitation design was chosen sits
    beside the performance that design then achieved, in the run results, a PNG and summary.md."""
    runs = tmp_path / "runs"
    for seed in (0, 1, 2):
        coadapt(runs, micro("sgmorph", seed=seed, cycles=4), threads=1)
    result = write_report(runs, tmp_path / "report")
    from sgmorph.coadapt import run_results

    from sgmorph.coadapt.plan import cycle_of_seed, recorded_choice
    from sgmorph.store import Store

    pairs = []
    for folder in sorted(runs.iterdir()):
        results, store = run_results(folder), Store(folder)
        returns: dict[int, list[float]] = {}
        for row in store.query('SELECT seed, design, "return" FROM episodes'):
            returns.setdefault(cycle_of_seed(int(row["seed"])), []).append(float(row["return"]))
        for c in results["cycles"]:
            choice = recorded_choice(store, results["run_id"], c["cycle"])
            if c["kind"] != "exploit":
                assert c["predicted_score"] is None and choice is None
                continue
            # the score the advisor gave the design it selected, beside the best return that design then had
            assert json.loads(choice["extra"])["selected"] and c["predicted_score"] == pytest.approx(choice["score"])
            assert c["design"] == pytest.approx(list(choice["design"]))
            assert c["best_return"] == pytest.approx(max(returns[c["cycle"]]))
            pairs.append((c["predicted_score"], c["best_return"]))
    assert len(pairs) == 6
    png = tmp_path / "report" / "prospective_halfcheetah_sgmorph.png"
    assert str(png) in result["files"] and png.read_bytes()[:4] == b"\x89PNG"
    summary = (tmp_path / "report" / "summary.md").read_text()
    (row,) = [line for line in summary.splitlines() if line.startswith("| sgmorph | 6 |")]
    raw = scipy.stats.spearmanr(*zip(*pairs)).statistic  # the recorded scores pooled, against what they achieved
    assert row.split("|")[6].strip() == f"{raw:+.2f}"


def test_the_generalist_is_pretrained_before_it_first_advises(tmp_path: Path) -> None:
    """With gnn_pretrain_iters the first exploitation choice comes from a generalist that has
    had those updates on the initial pool, and the count survives in the checkpoints."""
    from sgmorph.coadapt.plan import open_run, recorded_choice
    from sgmorph.nn.checkpoint import load_meta
    from sgmorph.rl.models import model_folder

    spec = micro("sgmorph", gnn_pretrain_iters=7, gnn_start_fraction=1.0)
    coadapt(tmp_path, spec, threads=1)
    store = open_run(tmp_path, spec)
    first_exploit = next(i for i in range(6) if recorded_choice(store, spec.run_id, i))
    advisor = recorded_choice(store, spec.run_id, first_exploit)["model_id"]
    (record,) = [r for r in store.models() if r["model_id"] == advisor]
    meta = load_meta(model_folder(store, record))
    # gnn_start_fraction 1: no update before the last initial design, one per episode of it
    assert meta["coadapt_pretrained"] and meta["coadapt_updates"] == 7 + 1


def test_methods_are_paired_by_seed_with_random() -> None:
    from sgmorph.report.summary import paired_with_random

    def run(label: str, seed: int, best: float, exploit: float, explore: float) -> dict:
        cycles = [{"kind": "initial", "best_return": 1.0}, {"kind": "exploit", "best_return": exploit},
                  {"kind": "explore", "best_return": explore}]
        return {"label": label, "seed": seed, "best": {"best_return": best}, "cycles": cycles}

    groups = {"random": [run("random", 0, 2.0, 0.0, 1.0), run("random", 1, 4.0, 0.0, 3.0)],
              "sgmorph": [run("sgmorph", 0, 3.0, 2.5, 1.0), run("sgmorph", 1, 3.5, 2.0, 1.0), run("sgmorph", 2, 9.0, 9.0, 1.0)]}
    lines = paired_with_random(groups)
    (row,) = [line for line in lines if line.startswith("| sgmorph")]
    # seed 2 has no random run; means 3.25 against 3.0: +8.3 %, higher on seed 0 only
    assert row == "| sgmorph | 2 | 3.250 | 3.000 | +8.3% | 1/2 | +0.250 | 1/2 |"
    assert not [line for line in lines if line.startswith("| random")]
    assert paired_with_random({"sgmorph": groups["sgmorph"]}) == []


def test_prospective_rho_compares_each_advisor_on_its_own_scale() -> None:
    """Two runs whose advisors order their choices perfectly but on scales 100x apart: per run
    and pooled after standardising, ρ = 1; the raw pooled ρ is fooled by the scales."""
    from sgmorph.report.summary import prospective_rho

    pairs = [{"run": "a", "morphology": "hc2", "score": s, "performance": p} for s, p in ((1.0, 5.0), (2.0, 6.0), (3.0, 7.0))]
    pairs += [{"run": "b", "morphology": "hc4", "score": s, "performance": p} for s, p in ((100.0, 1.0), (200.0, 2.0), (300.0, 3.0))]
    rho = prospective_rho(pairs)
    assert rho["per_run"] == pytest.approx(1.0) and rho["runs"] == 2
    assert rho["pooled"] == pytest.approx(1.0) and rho["within_graph"] == pytest.approx(1.0) and rho["graphs_within"] == 2
    assert rho["pooled_raw"] < 0.9

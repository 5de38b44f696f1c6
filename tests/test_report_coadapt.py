"""`report`: PNGs and a summary from co-adaptation run folders."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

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

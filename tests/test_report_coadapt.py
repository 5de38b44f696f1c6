"""`report`: PNGs and a summary from co-adaptation run folders."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from sgmorph.coadapt import coadapt
from sgmorph.report.coadapt import ReportError, best_so_far, write_report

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


def test_report_without_runs_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match="no co-adaptation runs"):
        write_report(tmp_path / "nothing", tmp_path / "out")

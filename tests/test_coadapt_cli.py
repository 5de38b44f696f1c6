"""`sgmorph coadapt` and `sgmorph report` through the CLI: flags reach the scale, JSON out,
user errors are one line and exit 1."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from sgmorph_cli.app import app

MICRO_FLAGS = ["--graphs", "2", "--initial-episodes", "1", "--episodes-per-design", "1", "--max-steps", "10",
               "--mlp-iters", "1", "--gnn-iters", "1", "--distill-iters", "2", "--distill-states", "32",
               "--particles", "2", "--pso-iters", "1", "--start-states", "2", "--checkpoint-every", "1"]


def test_coadapt_and_report_commands(tmp_path: Path) -> None:
    runner = CliRunner()
    runs = tmp_path / "runs"
    args = ["coadapt", "--env", "halfcheetah", "--method", "random", "--scale", "tiny", "--cycles", "1",
            "--runs", str(runs), "--json", *MICRO_FLAGS]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    run = json.loads(result.stdout)
    assert run["designs_built"] == 5 and run["episodes"] == 5  # 4 initial designs + 1 cycle
    assert run["run_id"].startswith("halfcheetah-random-tiny~") and run["run_id"].endswith("-s0")
    again = runner.invoke(app, args)  # the same command resumes: nothing left to do
    assert again.exit_code == 0 and json.loads(again.stdout)["episodes"] == 5

    report = runner.invoke(app, ["report", "--runs", str(runs), "--out", str(tmp_path / "rep"), "--json"])
    assert report.exit_code == 0, report.output
    files = json.loads(report.stdout)["files"]
    assert all(Path(f).exists() for f in files) and any(f.endswith("summary.md") for f in files)


def test_user_errors_are_one_line(tmp_path: Path) -> None:
    runner = CliRunner()
    # an unknown choice or a count the run cannot use is a usage error (2); an unknown family, an error (1)
    for extra, status in ((["--method", "evolution"], 2), (["--scale", "huge"], 2), (["--max-steps", "0"], 2),
                          (["--gnn-start-fraction", "1.5"], 2), (["--env", "nope"], 1)):
        args = ["coadapt", "--env", "halfcheetah", "--runs", str(tmp_path), *extra]
        if extra[0] == "--env":
            args = ["coadapt", *extra, "--runs", str(tmp_path)]
        result = runner.invoke(app, args)
        assert result.exit_code == status, (extra, result.output)
        assert "error:" in result.output and "Traceback" not in result.output
    assert not any(tmp_path.iterdir())  # no run folder was made

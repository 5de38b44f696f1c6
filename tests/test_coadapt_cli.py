"""`sgmorph coadapt` and `sgmorph report` through the CLI: flags reach the scale, JSON out,
user errors are one line and exit 1."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import typer
from typer.testing import CliRunner

from sgmorph.coadapt.scales import Scale
from sgmorph_cli.app import app
from sgmorph_cli.options import field_options

MICRO_FLAGS = ["--graphs", "2", "--initial-episodes", "1", "--episodes-per-design", "1", "--max-steps", "10",
               "--set", "sac.train_iters=1", "--set", "graph_sac.iters_per_episode=1", "--set", "distill.iterations=2",
               "--set", "distill.dataset_size=32", "--particles", "2", "--pso-iters", "1", "--start-states", "2",
               "--checkpoint-every", "1"]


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
                          (["--gnn-start-fraction", "1.5"], 2), (["--set", "sac.train_iter=3"], 2),
                          (["--set", "distill.iterations=0"], 2), (["--set", "sac.precision=float32"], 2),
                          (["--env", "nope"], 1)):
        args = ["coadapt", "--env", "halfcheetah", "--runs", str(tmp_path), *extra]
        if extra[0] == "--env":
            args = ["coadapt", *extra, "--runs", str(tmp_path)]
        result = runner.invoke(app, args)
        assert result.exit_code == status, (extra, result.output)
        assert "error:" in result.output and "Traceback" not in result.output
    assert not any(tmp_path.iterdir())  # no run folder was made


def test_every_field_of_scale_is_an_option() -> None:
    command = typer.main.get_command(app).commands["coadapt"]  # type: ignore[attr-defined]
    flags = {flag for p in command.params for flag in p.opts}
    counts = {"--" + f.name.replace("_", "-") for f in dataclasses.fields(Scale) if f.name != "learning"}
    assert counts | {"--set"} <= flags and "--learning" not in flags


def test_field_options_follow_the_dataclass() -> None:
    """A field added to the dataclass becomes an option, with its metadata's help; options not
    given are None; a float option refuses nan."""

    @dataclasses.dataclass(frozen=True)
    class Counts:
        mlp_iters: int = dataclasses.field(default=1000, metadata={"help": "Specialist updates."})
        gnn_pretrain_iters: int = dataclasses.field(default=0, metadata={"help": "A newly added field."})
        rate: float = dataclasses.field(default=0.5, metadata={"help": "A rate."})
        table: dict[str, int] = dataclasses.field(default_factory=dict)  # no help: no option

    toy = typer.Typer()
    seen: dict[str, Any] = {}

    @toy.command()
    @field_options(Counts, "counts", "Paper: {}.")
    def run(name: str = typer.Option("x", "--name"), counts: dict[str, Any] | None = None,
            last: int = typer.Option(0, "--last")) -> None:
        seen.update(name=name, counts=counts, last=last)

    result = CliRunner().invoke(toy, ["--gnn-pretrain-iters", "7", "--rate", "0.25", "--last", "3"])
    assert result.exit_code == 0, result.output
    assert seen == {"name": "x", "counts": {"mlp_iters": None, "gnn_pretrain_iters": 7, "rate": 0.25}, "last": 3}
    help_text = CliRunner().invoke(toy, ["--help"], env={"COLUMNS": "200"}).output
    assert "A newly added field. Paper: 0." in help_text and "Specialist updates. Paper: 1000." in help_text
    assert help_text.index("--name") < help_text.index("--mlp-iters") < help_text.index("--last")
    refused = CliRunner().invoke(toy, ["--rate", "nan"])
    assert refused.exit_code == 2 and "must be a finite number, not nan" in refused.output

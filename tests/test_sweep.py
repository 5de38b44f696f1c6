"""`sgmorph sweep`: runs of a product of methods × seeds in a local pool and under a
real local Ray, each the run `coadapt` makes; resumable after SIGKILL without duplicate
episodes; a failing run is reported and does not stop the others."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rich.console import Console
from typer.testing import CliRunner

from sgmorph.coadapt import coadapt, make_scale
from sgmorph.coadapt.results import run_results
from sgmorph.coadapt.sweep import RunStatus, sweep, sweep_specs
from sgmorph.store import Store
from sgmorph_cli.app import app
from sgmorph_cli.sweep_cmd import runs_table
from tests.processes import kill_when

sys.path.insert(0, str(Path(__file__).parent))
from test_coadapt import MICRO  # noqa: E402
from test_coadapt_resume import check_complete  # noqa: E402

SGMORPH = str(Path(sys.executable).parent / "sgmorph")


def micro_specs(methods: list[str], seeds: list[int] = [0], **changes: int):  # noqa: B006 (read only)
    return sweep_specs(["halfcheetah"], methods, seeds, "tiny", make_scale("tiny", **{**MICRO, **changes}))


def flags(**changes: int) -> list[str]:
    """MICRO (and changes) as sweep's flags: a count per flag, the learning overrides as --set."""
    values = {**MICRO, **changes}
    counts = [a for k, v in values.items() if k != "learning" for a in (f"--{k.replace('_', '-')}", str(v))]
    return counts + [a for k, v in values.get("learning", {}).items() for a in ("--set", f"{k}={v}")]


def returns(root: Path) -> list[list[float]]:
    return [c["returns"] for c in run_results(root)["cycles"]]


def corrupt(runs: Path, spec) -> None:
    """A run folder whose coadapt.json holds no run's settings: that run fails when it opens it."""
    (runs / spec.run_id).mkdir(parents=True)
    (runs / spec.run_id / "coadapt.json").write_text("[]")


def test_pool_sweep_runs_what_coadapt_runs_and_a_rerun_skips_them(tmp_path: Path) -> None:
    specs = micro_specs(["random", "sgmorph"], cycles=1)
    seen: set[tuple[str, str]] = set()
    statuses = sweep(tmp_path / "runs", specs, workers=2,
                     on_change=lambda ss: seen.update((s.run_id, s.state) for s in ss))
    assert [s.state for s in statuses] == ["finished", "finished"] and not any(s.skipped for s in statuses)
    assert {state for _, state in seen} == {"queued", "running", "finished"}
    for spec, status in zip(specs, statuses):
        root = tmp_path / "runs" / spec.run_id
        check_complete(Store(root), spec, run_results(root))
        assert status.episodes == run_results(root)["episodes"] and status.cycle == status.cycles
    coadapt(tmp_path / "alone", specs[0], threads=1)  # the sweep's run is the one coadapt makes
    assert returns(tmp_path / "runs" / specs[0].run_id) == returns(tmp_path / "alone" / specs[0].run_id)

    again = sweep(tmp_path / "runs", specs, workers=2)
    assert all(s.state == "finished" and s.skipped for s in again)
    assert [s.episodes for s in again] == [s.episodes for s in statuses]


@pytest.fixture
def local_ray():
    ray = pytest.importorskip("ray", reason="Ray is part of the dev extra: pip install -e '.[dev]'")
    ray.init(num_cpus=2, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_sweep_completes_and_a_failing_run_does_not_stop_the_others(tmp_path: Path, local_ray) -> None:
    specs = micro_specs(["random"], seeds=[0, 1, 2], cycles=1)
    corrupt(tmp_path, specs[2])
    statuses = sweep(tmp_path, specs, ray="auto")
    assert [s.state for s in statuses] == ["finished", "finished", "failed"]
    assert "not a co-adaptation run" in statuses[2].error
    for spec in specs[:2]:
        check_complete(Store(tmp_path / spec.run_id), spec, run_results(tmp_path / spec.run_id))
    assert local_ray.is_initialized()  # a Ray the caller started is left to the caller


def test_a_failing_run_is_shown_failed_in_the_table_and_the_others_finish(tmp_path: Path) -> None:
    specs = micro_specs(["random"], seeds=[0, 1], cycles=1)
    corrupt(tmp_path, specs[1])
    statuses = sweep(tmp_path, specs, workers=2)
    assert [s.state for s in statuses] == ["finished", "failed"]
    check_complete(Store(tmp_path / specs[0].run_id), specs[0], run_results(tmp_path / specs[0].run_id))
    console = Console(width=250, record=True)
    console.print(runs_table(statuses, "sweep", width=250))
    lines = {line.split("│")[1].strip(): line for line in console.export_text().splitlines() if "halfcheetah" in line}
    assert "failed" in lines[specs[1].run_id] and "not a co-adaptation run (holds list" in lines[specs[1].run_id]
    assert "finished" in lines[specs[0].run_id]

    # the command: exit status 1 while a run fails; its JSON rows say which and why
    args = ["sweep", "--env", "halfcheetah", "--methods", "random", "--seeds", "0,1", "--scale", "tiny",
            "--runs", str(tmp_path), "--json", *flags(cycles=1)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 1, result.output
    rows = {r["run_id"]: r for r in json.loads(result.stdout)}
    assert rows[specs[0].run_id]["state"] == "finished" and rows[specs[0].run_id]["skipped"]
    assert rows[specs[1].run_id]["state"] == "failed" and "not a co-adaptation run" in rows[specs[1].run_id]["error"]


def stored_episodes(runs: Path) -> int:
    return sum(Store(p.parent).query("SELECT count(*) AS n FROM episodes")[0]["n"] for p in runs.glob("*/coadapt.json")
               if (p.parent / "episodes").is_dir())


def test_sweep_killed_with_sigkill_resumes_without_duplicate_episodes(tmp_path: Path) -> None:
    changes = {"episodes_per_design": 4, "max_steps": 25}
    specs = micro_specs(["random"], seeds=[0, 1], **changes)
    planned = 2 * (4 * MICRO["initial_episodes"] + 2 * 4)
    args = [SGMORPH, "sweep", "--env", "halfcheetah", "--methods", "random", "--seeds", "0,1", "--scale", "tiny",
            "--runs", str(tmp_path), "--workers", "2", "--json", *flags(**changes)]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kill_when(proc, lambda: len(list(tmp_path.glob("*/episodes/**/*.parquet"))) >= 8, 240, "the sweep")
    time.sleep(1.0)  # the runs' processes end with the sweep that started them
    killed_at = stored_episodes(tmp_path)
    time.sleep(1.5)
    assert stored_episodes(tmp_path) == killed_at, "a run went on after its sweep was killed"
    assert 8 <= killed_at < planned

    statuses = sweep(tmp_path, specs, workers=2)
    assert [s.state for s in statuses] == ["finished", "finished"]
    for spec in specs:
        check_complete(Store(tmp_path / spec.run_id), spec, run_results(tmp_path / spec.run_id))
    assert stored_episodes(tmp_path) == planned


def test_bad_sweeps_are_refused_before_any_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    runner = CliRunner()
    base = ["sweep", "--env", "halfcheetah", "--scale", "tiny", "--runs", str(tmp_path / "runs")]
    for extra, status, message in (
            (["--methods", "random,evolution"], 2, "must be one of"),
            (["--methods", "random", "--seeds", "0,a"], 2, "--seeds must be comma-separated whole numbers"),
            (["--methods", "random", "--num-gpus", "1"], 2, "need --ray"),
            (["--methods", "random", "--ray", "auto", "--workers", "2"], 2, "--workers sizes the local pool"),
            (["--methods", "random", "--seeds", "0,0"], 1, "is listed twice"),
            (["--methods", "random", "--envs", "halfcheetah,nope"], 1, "nope"),
            (["--methods", "random", "--device", "gpu"], 2, "--device"),
            (["--methods", "random", "--device", "cuda:99"], 1, "no CUDA device")):
        result = runner.invoke(app, [*base, *extra])
        assert result.exit_code == status, (extra, result.output)
        assert message in result.output and "Traceback" not in result.output
    monkeypatch.setitem(sys.modules, "ray", None)  # as where Ray is not installed
    result = runner.invoke(app, [*base, "--methods", "random", "--ray", "auto"])
    assert result.exit_code == 1 and "pip install 'sgmorph[ray]'" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "runs").exists()  # nothing was written


def test_a_status_follows_the_events_of_its_run() -> None:
    (spec,) = micro_specs(["random"])
    status = RunStatus(spec, 6)
    status.apply({"event": "start"})
    status.apply({"event": "cycle", "cycle": 5, "done": 1})  # cycle 5 of 6, one episode of it stored
    status.apply({"event": "episode", "return": 0.5})
    status.apply({"event": "episode", "return": 0.25})
    assert (status.state, status.cycle, status.episodes, status.best) == ("running", 5, 4 + 1 + 2, 0.5)
    status.apply({"event": "end", "state": "failed", "error": "boom"})
    status.apply({"event": "episode", "return": 0.75})  # arrived after the end: changes nothing
    assert status.row()["state"] == "failed" and status.row()["error"] == "boom" and status.best == 0.5


def test_sweep_into_merges_the_finished_runs_and_prints_one_line_per_run_without_a_terminal(tmp_path: Path) -> None:
    """`sweep --into STORE` merges every finished run's store into STORE (again: adds
    nothing); without a TTY the sweep prints one line per finished run, and its table fits 80 columns."""
    into = tmp_path / "lab"
    args = ["sweep", "--env", "halfcheetah", "--methods", "random", "--seeds", "0,1", "--scale", "tiny",
            "--runs", str(tmp_path / "runs"), "--into", str(into), "--workers", "2", *flags(cycles=1)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    specs = micro_specs(["random"], seeds=[0, 1], cycles=1)
    ended = [line for line in result.output.splitlines() if line.startswith(tuple(s.run_id + ":" for s in specs))]
    assert sorted(ended) == sorted(set(ended)) and len(ended) == 2 and all("finished" in line for line in ended)
    assert all(len(line) <= 80 for line in result.output.splitlines() if line.startswith(("┃", "│", "┏", "└")))
    assert "finished before" not in result.output
    runs = [Store(tmp_path / "runs" / s.run_id) for s in specs]
    want = sorted(r["episode_id"] for st in runs for r in st.query("SELECT episode_id FROM episodes"))
    merged = Store(into)
    assert sorted(r["episode_id"] for r in merged.query("SELECT episode_id FROM episodes")) == want
    assert len(merged.models()) == sum(len(st.models()) for st in runs)
    from sgmorph.store import validate

    assert validate(merged).ok
    again = CliRunner().invoke(app, [*args, "--json"])
    assert again.exit_code == 0, again.output
    assert json.loads(again.stdout)["merged"]["batches"] == 0

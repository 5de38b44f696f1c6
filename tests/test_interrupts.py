"""Ctrl-C says what it kept: a real SIGINT sent to a real `sgmorph` process
while it works, then the exit status, the line it printed and the store it left."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sgmorph.collect import RandomPolicy, collect
from sgmorph.morphology import get_morphology
from sgmorph.config import load_config
from sgmorph.interrupts import Interrupted
from sgmorph.rl.training import planned_updates, train_generalist
from sgmorph.store import Store, validate
from sgmorph_cli.app import app

SGMORPH = str(Path(sys.executable).with_name("sgmorph"))
ANSI = re.compile(r"\x1b\[[0-9;?]*[a-zA-Z]")
WAIT_S = 240  # the machine is shared: starting and the first steps can be slow


class Running:
    """A `sgmorph` subprocess whose stderr (its progress bar, forced on) is read as it comes."""

    def __init__(self, *args: str) -> None:
        env = dict(os.environ, FORCE_COLOR="1", COLUMNS="200")  # progress drawn though stderr is a pipe
        # a test runner started in the background may ignore SIGINT; sgmorph keeps an ignored one ignored
        self.proc = subprocess.Popen([SGMORPH, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env=env, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        self.chunks: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for chunk in iter(lambda: self.proc.stderr.read(1), ""):  # type: ignore[union-attr]
            self.chunks.append(chunk)

    @property
    def stderr(self) -> str:
        return ANSI.sub("", "".join(self.chunks))

    def wait_for(self, pattern: str) -> re.Match[str]:
        """The first match of `pattern` in stderr, waiting for it while the process runs."""
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            match = re.search(pattern, self.stderr)
            if match:
                return match
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        self.proc.kill()
        pytest.fail(f"no {pattern!r} in the output of sgmorph:\n{self.stderr[-2000:]}")

    def interrupt(self) -> None:
        self.proc.send_signal(signal.SIGINT)

    def interrupted(self) -> str:
        """Ctrl-C, then the end: exit status 130, nothing on stdout, and the one line it said."""
        self.interrupt()
        status, out, said = self.finish()
        assert status == 130 and out == "", (status, out)
        (line,) = said
        return line

    def finish(self) -> tuple[int, str, list[str]]:
        """Exit status, stdout and the lines after the progress bar (what it said it kept)."""
        assert self.proc.stdout is not None
        out = self.proc.stdout.read()  # stderr is the reader's (communicate() would take from it)
        self.proc.wait(timeout=WAIT_S)
        self.reader.join(timeout=10)
        lines = [line.strip() for line in self.stderr.replace("\r", "\n").splitlines()]
        return self.proc.returncode, out, [line for line in lines if line.startswith(("interrupted:", "error:"))]


def strictly_valid(root: Path) -> None:
    report = validate(Store(root), strict=True)  # what `sgmorph store validate --strict` runs
    assert report.ok, report.problems + [str(p) for p in report.leftovers]


@pytest.fixture
def small_store(tmp_path: Path) -> Path:
    """A store of three short random-action episodes of hc2."""
    root = tmp_path / "store"
    morph = get_morphology("halfcheetah", "hc2")
    collect(Store(root), morph, [0.4, 0.4], 3, RandomPolicy(morph.dof, 0), seed=0, max_steps=30)
    return root


def test_ctrl_c_in_collect_commits_the_finished_episodes_and_says_how_many(tmp_path: Path) -> None:
    root = tmp_path / "store"
    run = Running("collect", "--env", "halfcheetah", "--morphology", "hc2", "--episodes", "100000",
                  "--max-steps", "40", "--flush-every", "3", "--seed", "1", "--store", str(root))
    run.wait_for(r"committed 3 episodes")
    line = run.interrupted()
    match = re.fullmatch(r"interrupted: collect stopped after (\d+) of 100000 episodes: committed (\d+) finished "
                         rf"episodes? to the store {re.escape(str(root))} \(the episode being run is dropped\)", line)
    assert match and match[1] == match[2], line
    kept = int(match[1])
    assert kept >= 3  # the committed batch and every episode finished after it
    store = Store(root)
    assert store.query("SELECT count(*) AS n FROM episodes")[0]["n"] == kept
    assert store.query("SELECT count(DISTINCT seed) AS n FROM episodes")[0]["n"] == kept  # none twice
    strictly_valid(root)


@pytest.fixture
def terminal_ctrl_c():
    """Python's own Ctrl-C handler for the test: a Ctrl-C ignored when the process started (a
    background job's) stays ignored by design, and this test is of a terminal's Ctrl-C."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_resume_after_ctrl_c_makes_the_updates_the_interrupted_run_had_left(small_store: Path,
                                                                              terminal_ctrl_c: None) -> None:
    """The run plans 8 updates and is interrupted after the 3rd: --resume without --iterations
    makes the 5 left, and a resume of the finished generalist makes graph_sac.iterations more."""
    store, config = Store(small_store), load_config(overrides=["graph_sac.iterations=4"])

    def ctrl_c_at_3(update: int, metrics: dict[str, float]) -> None:
        if update == 3:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(Interrupted, match="stopped after 3 of 8 updates.*makes the 5 updates left"):
        train_generalist(store, "halfcheetah", config, iterations=8, seed=0, progress=ctrl_c_at_3)
    assert planned_updates(store, "halfcheetah", config, resume=True) == 5
    assert planned_updates(store, "halfcheetah", config, iterations=2, resume=True) == 2
    resumed = train_generalist(store, "halfcheetah", config, resume=True, seed=0)
    assert resumed["iterations"] == 5 and resumed["iterations_total"] == 8
    assert planned_updates(store, "halfcheetah", config, resume=True) == 4  # finished: graph_sac.iterations more


def test_ctrl_c_in_train_generalist_registers_the_network_marked_interrupted_and_resume_continues_it(
        small_store: Path, runner: CliRunner) -> None:
    run = Running("train-generalist", "--iterations", "1000000", "--seed", "0", "--store", str(small_store))
    run.wait_for(r"train-generalist halfcheetah\s+[1-9]\d*/1000000")
    line = run.interrupted()
    match = re.fullmatch(r"interrupted: train-generalist halfcheetah: stopped after (\d+) of 1000000 updates; "
                         r"saved and registered the generalist (\S+) as it stands \(marked interrupted\); "
                         r"`sgmorph train-generalist --env halfcheetah --resume` makes the (\d+) updates left", line)
    assert match, line
    done, model_id = int(match[1]), match[2]
    assert int(match[3]) == 1000000 - done
    (record,) = Store(small_store).models()
    assert record["model_id"] == model_id and json.loads(record["extra"])["interrupted"] is True
    meta = json.loads((small_store / record["path"] / "model.json").read_text())
    assert meta["interrupted"] is True and meta["iterations"] == meta["iterations_total"] == done >= 1
    strictly_valid(small_store)

    resumed = runner.invoke(app, ["train-generalist", "--resume", "--iterations", "2", "--json",
                                  "--store", str(small_store)])
    assert resumed.exit_code == 0, resumed.output
    (result,) = json.loads(resumed.stdout)
    assert result["parent"] == model_id and result["iterations_total"] == done + 2


def test_ctrl_c_in_distill_says_a_rerun_distills_again(small_store: Path) -> None:
    train_generalist(Store(small_store), "halfcheetah", iterations=2, seed=0)
    run = Running("distill", "--env", "halfcheetah", "--morphology", "hc2", "--design", "0.3,0.5",
                  "--iterations", "1000000", "--dataset-size", "60", "--store", str(small_store))
    run.wait_for(r"distill halfcheetah/hc2")
    time.sleep(0.5)
    line = run.interrupted()
    # "distill stopped after N of 1000000 transfer updates; " if it came in the transfer updates
    assert re.fullmatch(r"interrupted: (distill stopped after \d+ of 1000000 transfer updates; )?no specialist was "
                        r"saved; the same command distills it again from the start", line), line
    assert [r["kind"] for r in Store(small_store).models()] == ["generalist"]
    strictly_valid(small_store)


def test_ctrl_c_in_coadapt_says_where_the_same_command_resumes(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    run = Running("coadapt", "--env", "halfcheetah", "--scale", "tiny", "--initial-episodes", "9999",
                  "--max-steps", "30", "--runs", str(runs))
    run.wait_for(r"episodes\s+[1-9]\d*/9999")
    line = run.interrupted()
    (folder,) = runs.iterdir()
    match = re.search(rf"coadapt run {folder.name} keeps its (\d+) committed episodes and the checkpoints saved so "
                      rf"far in {re.escape(str(folder))}; the same command resumes it at cycle 1 of \d+, episode (\d+) "
                      r"\(redoing the updates made since the last checkpoint\)$", line)
    assert match and line.startswith("interrupted: "), line
    kept = int(match[1])
    assert kept >= 1 and int(match[2]) == kept + 1
    assert Store(folder).query("SELECT count(*) AS n FROM episodes")[0]["n"] == kept
    strictly_valid(folder)


def test_a_second_ctrl_c_aborts_at_once(small_store: Path) -> None:
    # updates of large batches: the first Ctrl-C waits for the update under way, the second does not
    run = Running("train-generalist", "--iterations", "1000000", "--set", "graph_sac.batch_per_graph=5000", "--store", str(small_store))
    run.wait_for(r"train-generalist halfcheetah\s+[1-9]\d*/1000000")
    run.interrupt()
    time.sleep(0.3)
    run.interrupt()
    status, out, said = run.finish()
    assert status == 130 and out == ""
    assert said == ["interrupted: aborted by a second Ctrl-C; only what was already committed or saved is kept"]
    assert Store(small_store).models() == []  # the save the first Ctrl-C asked for never started
    strictly_valid(small_store)


def test_a_ctrl_c_between_a_batchs_two_files_waits_for_its_commit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The Ctrl-C arrives right after a batch's steps file is written, before its episodes file:
    the batch still commits whole, the store holds no leftover, and collect says so."""
    import sgmorph.store.store as store_module
    from sgmorph import interrupts
    from sgmorph.interrupts import Interrupted

    real, pressed = store_module.write_parquet_atomic, []

    def write_then_ctrl_c(path: Path, *args: object, **kwargs: object) -> None:
        real(path, *args, **kwargs)
        if "steps" in path.parts and not pressed:  # once: the first batch's steps file
            pressed.append(path)
            signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(store_module, "write_parquet_atomic", write_then_ctrl_c)
    before = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    interrupts.install()
    store = Store(tmp_path / "store")
    m = get_morphology("halfcheetah", "hc2")
    try:
        with pytest.raises(Interrupted, match="committed 2 finished episodes"):
            collect(store, m, "random", 4, RandomPolicy(m.dof, seed=0), seed=0, flush_every=2, max_steps=5)
    finally:
        signal.signal(signal.SIGINT, before)
    report = validate(Store(store.root), strict=True)
    assert report.ok, report.problems
    assert report.episodes == 2

"""Crash safety: SIGKILL a raw writer loop and a running `sgmorph collect` at random moments.

After every kill the store validates, every episode reported committed is present, and
readers ignore the leftovers; `validate --fix` then removes them. bench/store_crash.py
runs the same with more kills and bigger batches.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import tempfile
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

from sgmorph.store import Store, validate

KILLS = 20

WRITER = """
import sys, numpy as np
from sgmorph.morphology import get_morphology
from sgmorph.store import Episode, Store
m = get_morphology("halfcheetah", "hc6")
store, rng = Store(sys.argv[1]), np.random.default_rng(int(sys.argv[2]))
f = lambda *s: rng.standard_normal(s).astype(np.float32)
def ep(t):
    return Episode(f(t, 5), f(t, 6, 2), f(t, 6), f(t), f(t, 5), f(t, 6, 2), np.zeros(t, bool), np.arange(t) == t - 1)
while True:
    ids = store.write_episodes(m, m.design_space.sample(seed=rng), [ep(int(n)) for n in rng.integers(50, 2000, 3)])
    print("committed", *ids, flush=True)
"""

COLLECT = "from sgmorph_cli.app import main; main()"


def _committed(text: str) -> set[str]:
    """Episode ids from complete 'committed ...' lines (a kill may cut the last line)."""
    ids: set[str] = set()
    for line in text.splitlines(keepends=True):
        if line.startswith("committed") and line.endswith("\n"):
            ids.update(w for w in line.split()[1:] if w.count("-") == 2)
    return ids


def _kill_at_random(cmd: list[str], marker: str, delay: float, stream: str) -> tuple[str, int]:
    """Start `cmd`, wait for its first line starting with `marker` on `stream`, then SIGKILL it
    after `delay` seconds; return everything it wrote on `stream` and its exit status."""
    pipe = subprocess.PIPE
    other = tempfile.TemporaryFile("w+")  # the stream not read: kept, so that a failure shows it
    proc = subprocess.Popen(cmd, stdout=pipe if stream == "stdout" else other, stderr=pipe if stream == "stderr" else other,
                            text=True, env={**os.environ, "COLUMNS": "4000"})
    source = proc.stdout if stream == "stdout" else proc.stderr
    assert source is not None
    seen = []
    for line in source:
        seen.append(line)
        if line.startswith(marker):
            break
    time.sleep(delay)  # kill moments after the first commit: during episodes, writes, renames
    proc.send_signal(signal.SIGKILL)
    rest = source.read()
    proc.wait(timeout=30)
    other.seek(0)
    return "".join(seen) + rest + other.read(), proc.returncode


def _check_after_kill(root: Path, reported: set[str]) -> int:
    report = validate(Store(root))
    assert report.ok, report.problems
    store = Store(root)
    stored = {r["episode_id"] for r in store.query("SELECT episode_id FROM episodes")}
    assert reported <= stored, sorted(reported - stored)[:3]
    if stored:
        n = store.query("SELECT sum(num_steps)::BIGINT AS n FROM episodes")[0]["n"]
        assert store.query("SELECT count(*) AS n FROM steps")[0]["n"] == n
    return len(report.leftovers)


def _finish(root: Path) -> None:
    before = {r["episode_id"] for r in Store(root).query("SELECT episode_id FROM episodes")}
    assert validate(Store(root), fix=True).ok
    assert validate(Store(root), strict=True).ok
    assert not list(root.rglob("*.partial"))
    assert {r["episode_id"] for r in Store(root).query("SELECT episode_id FROM episodes")} == before


def _kill_series(root: Path, command: Callable[[int], list[str]], marker: str, stream: str, seed: int) -> set[str]:
    """KILLS // 2 kills of `command(k)`, each checked; return the episode ids reported committed."""
    rng = random.Random(seed)
    reported: set[str] = set()
    for k in range(seed, seed + KILLS // 2):
        text, rc = _kill_at_random(command(k), marker, rng.uniform(0, 0.4), stream)
        assert rc == -signal.SIGKILL, text
        reported |= _committed(text)
        _check_after_kill(root, reported)
    return reported


def _two_writers(root: Path, command: Callable[[int], list[str]], marker: str, stream: str) -> None:
    """Two series of kills at once on the same store (two cores; concurrent writers), KILLS in all."""
    with ThreadPoolExecutor(2) as pool:
        series = [pool.submit(_kill_series, root, command, marker, stream, seed) for seed in (0, 1000)]
        reported = set().union(*(f.result() for f in series))
    assert reported, "no batch was committed before any kill: kill later"
    _check_after_kill(root, reported)
    _finish(root)


def test_sigkill_raw_writer(tmp_path: Path) -> None:
    root = tmp_path / "store"
    _two_writers(root, lambda k: [sys.executable, "-c", WRITER, str(root), str(k)], "committed", "stdout")


def test_sigkill_collect(tmp_path: Path) -> None:
    root = tmp_path / "store"

    def command(k: int) -> list[str]:
        return [sys.executable, "-c", COLLECT, "collect", "--env", "crawler", "--morphology", "cr3", "--episodes",
                "100000", "--seed", str(k), "--max-steps", "40", "--flush-every", "1", "--store", str(root)]

    _two_writers(root, command, "committed", "stderr")

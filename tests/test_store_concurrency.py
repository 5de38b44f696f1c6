"""Readers see only complete batches while a writer (and a compaction) runs."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from sgmorph.store import Store, compact, validate

WRITER = """
import sys, numpy as np
from sgmorph.morphology import get_morphology
from sgmorph.store import Episode, Store
m = get_morphology("crawler", "cr3")
store, rng = Store(sys.argv[1]), np.random.default_rng(0)
def ep(t):
    f = lambda *s: rng.standard_normal(s).astype(np.float32)
    return Episode(f(t, 5), f(t, 3, 2), f(t, 3), f(t), f(t, 5), f(t, 3, 2), np.zeros(t, bool), np.arange(t) == t - 1)
for k in range(int(sys.argv[2])):
    ids = store.write_episodes(m, m.design_space.sample(seed=k), [ep(int(n)) for n in rng.integers(50, 3000, 4)])
    print(*ids, flush=True)
"""


def test_readers_see_only_complete_files_while_a_writer_runs(tmp_path: Path) -> None:
    root = tmp_path / "store"
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(root), "40"], stdout=subprocess.PIPE, text=True)
    checks = compactions = 0
    try:
        while writer.poll() is None or checks < 3:
            store = Store(root)
            if not (root / "episodes").exists():
                time.sleep(0.02)
                continue
            rows = store.query(
                "SELECT e.episode_id, e.num_steps, count(s.frame_index) AS n, max(s.frame_index) AS last "
                "FROM episodes e LEFT JOIN steps s USING (episode_id) GROUP BY ALL"
            )
            assert all(r["n"] == r["num_steps"] and r["last"] == r["num_steps"] - 1 for r in rows), rows
            total = sum(r["num_steps"] for r in rows)
            if rows:
                assert len(store.load_transitions("crawler", "cr3")) == total
            checks += 1
            if checks % 4 == 0:
                compact(Store(root))
                compactions += 1
    finally:
        writer.wait(timeout=60)
    assert writer.returncode == 0
    committed = writer.stdout.read().split() if writer.stdout else []
    final = Store(root)
    assert sorted(r["episode_id"] for r in final.query("SELECT episode_id FROM episodes")) == sorted(committed)
    assert checks >= 3 and compactions >= 1
    assert validate(final, strict=True).ok

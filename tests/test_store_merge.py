"""`store merge`: two runs' stores merged into a third hold the sum of their
episodes and models, a second merge adds nothing, a conflicting body or a damaged source file
is refused before anything is written, and a merge killed with SIGKILL completes when run again
with nothing half-visible in between."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sgmorph.errors import StoreError
from sgmorph.morphology import get_morphology, load_family_file
from sgmorph.nn.checkpoint import save_checkpoint
from sgmorph.store import Episode, Store, validate
from sgmorph.store.merge import merge
from sgmorph_cli.app import app
from tests.test_store_identity import family_copy, move_front_leg, tree


def episodes(num_nodes: int, count: int, seed: int, steps: int = 4) -> list[Episode]:
    rng = np.random.default_rng(seed)
    f = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    return [Episode(f(steps, 5), f(steps, num_nodes, 2), f(steps, num_nodes), f(steps), f(steps, 5),
                    f(steps, num_nodes, 2), np.zeros(steps, bool), np.arange(steps) == steps - 1, seed=seed + k)
            for k in range(count)]


def run_store(root: Path, graphs: tuple[str, ...], seed: int, batches: int = 2) -> Store:
    """A store as one run leaves it: episodes of some graphs, a registered checkpoint."""
    store = Store(root)
    for g in graphs:
        m = get_morphology("halfcheetah", g)
        for b in range(batches):
            store.write_episodes(m, m.design_space.sample(seed=seed + b), episodes(m.dof, 2, 100 * seed + b))
    save_checkpoint(root / "checkpoints" / f"g{seed}", {"w": torch.full((3,), float(seed))}, {"family": "halfcheetah"})
    store.register_model({"kind": "generalist", "path": f"checkpoints/g{seed}", "family": "halfcheetah"})
    return store


def counts(store: Store) -> tuple[int, int, int]:
    row = store.query("SELECT count(*) AS e, coalesce(sum(num_steps), 0)::BIGINT AS s FROM episodes")[0]
    return int(row["e"]), int(row["s"]), len(store.models())


def test_two_runs_merged_into_a_third_hold_the_sum_and_merging_again_adds_nothing(tmp_path: Path) -> None:
    a = run_store(tmp_path / "a", ("hc4", "hc2"), seed=1)
    b = run_store(tmp_path / "b", ("hc4",), seed=2)
    dst = Store(tmp_path / "all")
    report = merge([a, b], dst)
    assert report.batches == 6 and report.models == 2 and report.skipped_batches == 0
    got, ea, eb = counts(dst), counts(a), counts(b)
    assert got == tuple(x + y for x, y in zip(ea, eb))
    assert len(dst.load_transitions("halfcheetah", "hc4")) == len(a.load_transitions("halfcheetah", "hc4")) + len(
        b.load_transitions("halfcheetah", "hc4"))
    assert validate(dst).ok, validate(dst).problems
    before = tree(dst.root)
    again = merge([a, b], dst)
    assert (again.batches, again.models, again.skipped_batches, again.skipped_models) == (0, 0, 6, 2)
    assert tree(dst.root) == before
    result = CliRunner().invoke(app, ["store", "merge", str(a.root), str(b.root), "--store", str(dst.root), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["batches"] == 0
    assert tree(dst.root) == before


def test_merge_skips_batches_that_dst_compacted(tmp_path: Path) -> None:
    from sgmorph.store import compact

    a = run_store(tmp_path / "a", ("hc4",), seed=1, batches=3)
    dst = Store(tmp_path / "all")
    merge([a], dst)
    compact(dst)
    assert merge([a], dst).batches == 0
    assert counts(Store(dst.root)) == counts(a)


def test_a_conflicting_body_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    old = load_family_file(family_copy(tmp_path / "f1", "lab")).morphology("hc4")
    new = load_family_file(family_copy(tmp_path / "f2", "lab", move_front_leg)).morphology("hc4")
    a, b = Store(tmp_path / "a"), Store(tmp_path / "b")
    a.write_episodes(old, np.full(old.design_space.dim, 0.4), episodes(old.dof, 2, 0))
    b.write_episodes(new, np.full(new.design_space.dim, 0.4), episodes(new.dof, 2, 1))
    dst = run_store(tmp_path / "dst", ("hc2",), seed=3)
    before = tree(dst.root)
    with pytest.raises(StoreError, match="lab/hc4: fthigh.mount is 0.3 here but 1.0 in the store .*new id"):
        merge([a, b], dst)
    assert tree(dst.root) == before
    result = CliRunner().invoke(app, ["store", "merge", str(b.root), str(a.root), "--store", str(dst.root)])
    assert result.exit_code == 1 and len(result.output.strip().splitlines()) == 1
    assert "lab/hc4: fthigh.mount is 1.0 here but 0.3" in result.output
    assert tree(dst.root) == before


def test_a_damaged_source_file_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    a = run_store(tmp_path / "a", ("hc4",), seed=1)
    b = run_store(tmp_path / "b", ("hc2",), seed=2)
    steps = sorted((b.root / "steps").rglob("*.parquet"))[0]
    data = bytearray(steps.read_bytes())
    data[len(data) // 2] ^= 0xFF
    steps.write_bytes(bytes(data))
    dst = tmp_path / "dst"
    with pytest.raises(StoreError, match="damaged"):
        merge([a, b], Store(dst))
    assert not (dst / "episodes").exists() and not (dst / "checkpoints").exists()


MERGER = """
import sys
from sgmorph.store import Store
from sgmorph.store.merge import merge
merge([Store(sys.argv[1])], Store(sys.argv[2]))
"""


def test_a_merge_killed_with_sigkill_completes_when_run_again(tmp_path: Path) -> None:
    src = run_store(tmp_path / "src", ("hc4", "hc2", "hc6"), seed=5, batches=6)
    dst = tmp_path / "dst"
    want = {r["episode_id"] for r in src.query("SELECT episode_id FROM episodes")}
    kills = 0
    for delay in (0.0, 0.01, 0.03):
        proc = subprocess.Popen([sys.executable, "-c", MERGER, str(src.root), str(dst)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 300  # a loaded machine can take long to start Python
        while proc.poll() is None and time.monotonic() < deadline:  # wait for its first committed batch
            if (dst / "episodes").is_dir() and any((dst / "episodes").rglob("*.parquet")):
                break
            time.sleep(0.001)
        time.sleep(delay)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.wait(timeout=30)
        assert proc.returncode in (0, -signal.SIGKILL), proc.stderr.read() if proc.stderr else ""  # type: ignore[union-attr]
        if not dst.exists():
            continue  # killed before it wrote anything
        report = validate(Store(dst))  # what readers see: whole batches only
        assert report.ok, report.problems
        seen = {r["episode_id"] for r in Store(dst).query("SELECT episode_id FROM episodes")}
        assert seen <= want
    assert kills >= 1
    merge([src], Store(dst))
    store = Store(dst)
    assert {r["episode_id"] for r in store.query("SELECT episode_id FROM episodes")} == want
    assert counts(store) == counts(src)
    assert validate(store, fix=True).ok
    assert merge([src], Store(dst)).batches == 0


def test_merge_into_itself_and_missing_sources_are_refused(tmp_path: Path) -> None:
    a = run_store(tmp_path / "a", ("hc2",), seed=1, batches=1)
    with pytest.raises(StoreError, match="into itself"):
        merge([a], Store(a.root))
    result = CliRunner().invoke(app, ["store", "merge", str(tmp_path / "nope"), "--store", str(tmp_path / "d")])
    assert result.exit_code == 1 and "no store" in result.output
    assert not (tmp_path / "d").exists()
    os.environ.get("SGMORPH_STORE")

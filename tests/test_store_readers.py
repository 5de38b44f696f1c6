"""The store is readable by others as docs/store.md says: its recipes for
pandas, polars, DuckDB and pyarrow, run as written, read exactly the committed transitions
of one morphology and the committed episodes of all, on a store with more than one
morphology, an uncommitted steps file and the leftovers of an interrupted compaction."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sgmorph.morphology import get_morphology
from sgmorph.store import Episode, Store, compact, validate

DOC = Path(__file__).resolve().parents[1] / "docs" / "store.md"
CR3, CR4 = get_morphology("crawler", "cr3"), get_morphology("crawler", "cr4")
LIBRARIES = ("pandas", "polars", "duckdb", "pyarrow")


def _recipes() -> dict[str, str]:
    """The python blocks of the section 'Reading the store without sgmorph', by the library they use."""
    section = DOC.read_text().split("## Reading the store without sgmorph", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    return {lib: b for b in blocks for lib in LIBRARIES if re.search(rf"^import {lib}\b", b, re.M)}


def _episode(t: int, n: int, rng: np.random.Generator) -> Episode:
    f = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    return Episode(f(t, 5), f(t, n, 2), f(t, n), f(t), f(t, 5), f(t, n, 2), np.zeros(t, bool), np.arange(t) == t - 1)


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(3)
    store = Store(tmp_path_factory.mktemp("readers") / "store")
    for k in range(2):
        store.write_episodes(CR3, CR3.design_space.sample(seed=k), [_episode(7 + k, 3, rng) for _ in range(2)])
    store.write_episodes(CR4, CR4.design_space.sample(seed=0), [_episode(5, 4, rng)])
    # an interrupted compaction: the compacted pair is committed, the files it supersedes are still there
    parts = [p for t in ("episodes", "steps") for p in (store.root / t).rglob("morphology=cr3/*.parquet")]
    kept = {p: p.read_bytes() for p in parts}
    compact(store)
    for path, data in kept.items():
        path.write_bytes(data)
    # an interrupted write: a steps file whose episodes file never came
    [lost] = Store(store.root).write_episodes(CR3, CR3.design_space.sample(seed=9), [_episode(11, 3, rng)])[:1]
    (store.root / "episodes" / "family=crawler" / "morphology=cr3" / f"{lost.rsplit('-', 1)[0]}-v1.parquet").unlink()
    report = validate(Store(store.root))
    assert report.ok and len(report.leftovers) == 5  # 2 + 2 superseded, 1 uncommitted
    return store.root


def _column(table: object, name: str) -> np.ndarray:
    if isinstance(table, pd.DataFrame):
        return table[name].to_numpy()
    return np.asarray(table[name].to_numpy())  # type: ignore[index]


def test_the_docs_have_a_recipe_for_each_reader() -> None:
    assert set(_recipes()) == set(LIBRARIES)


@pytest.mark.parametrize("library", LIBRARIES)
def test_a_recipe_reads_what_sgmorph_reads(root: Path, library: str) -> None:
    code = _recipes()[library].replace('"sgmorph-store"', repr(str(root)))
    space: dict[str, object] = {}
    exec(compile(code, f"docs/store.md ({library})", "exec"), space)
    store = Store(root)
    ids = sorted(r["episode_id"] for r in store.query("SELECT episode_id FROM episodes"))
    assert sorted(_column(space["episodes"], "episode_id")) == ids  # every morphology, each episode once
    want = store.load_transitions("crawler", "cr3")
    steps = space["steps"]
    assert len(steps) == len(want) == 2 * 7 + 2 * 8  # type: ignore[arg-type]
    assert np.array_equal(np.sort(_column(steps, "reward")), np.sort(want.reward.numpy()))


def test_the_raw_glob_over_all_morphologies_is_what_the_docs_warn_of(root: Path) -> None:
    """Why the recipes read one morphology folder: the steps of cr3 and cr4 differ in width."""
    with pytest.raises(Exception, match="(?i)fixed_size_list|schema|merge"):
        pd.read_parquet(root / "steps")

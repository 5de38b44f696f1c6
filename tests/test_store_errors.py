"""Bad stores: a damaged committed file, a store path that does not exist, leftovers under --strict.

Each case is checked through the library and the CLI: one line naming what is wrong and
where, exit 1, no traceback, and nothing created or changed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import duckdb
import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner, Result

from sgmorph.errors import StoreError
from sgmorph.morphology import get_morphology
from sgmorph.store import Episode, Store, compact, validate
from sgmorph.store.catalog import query_error
from sgmorph.store.files import DamagedFileError
from sgmorph_cli.app import app

CR3 = get_morphology("crawler", "cr3")
HINT = "check the store with `sgmorph store validate`"


def _episode(t: int) -> Episode:
    z = np.zeros
    return Episode(z((t, 5)), z((t, 3, 2)), z((t, 3)), np.arange(t), z((t, 5)), z((t, 3, 2)), z(t, bool), z(t, bool) | True)


def _tree(root: Path) -> dict[str, bytes]:
    """Every file and folder under root with its bytes, but the (empty) lock files that compact
    and validate --fix take: equal before and after means no data changed."""
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else b"<dir>") for p in sorted(root.rglob("*"))
            if p.name not in (".compact.lock", ".writers.lock")}


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """A store with two batches of crawler/cr3 (so compact has something to merge)."""
    store = Store(tmp_path / "store")
    for k in range(2):
        store.write_episodes(CR3, CR3.design_space.sample(seed=k), [_episode(4), _episode(3)])
    return store.root


def _files(root: Path, table: str) -> list[Path]:
    return sorted((root / table).rglob("*.parquet"))


DAMAGE: dict[str, tuple[Callable[[bytes], bytes], str]] = {
    # how the bytes are damaged, and the reason validate gives (pyarrow's words)
    "truncated": (lambda b: b[:100], "Parquet magic bytes not found in footer"),
    "empty": (lambda b: b"", "Parquet file size is 0 bytes"),
    "footer": (lambda b: _zero_footer(b), "Couldn't deserialize thrift: TProtocolException: Invalid data"),
}


def _zero_footer(data: bytes) -> bytes:
    """Zeros over the footer, its length and the magic bytes kept (DuckDB's error names no file then)."""
    n = int.from_bytes(data[-8:-4], "little")
    return data[: -8 - n] + bytes(n) + data[-8:]


def _damage(path: Path, how: str) -> None:
    path.write_bytes(DAMAGE[how][0](path.read_bytes()))


@pytest.mark.parametrize("how", sorted(DAMAGE))
@pytest.mark.parametrize("table", ["episodes", "steps", "morphologies"])
def test_readers_name_the_damaged_file(root: Path, table: str, how: str) -> None:
    path = _files(root, table)[0]
    _damage(path, how)
    before = _tree(root)
    message = f"{path}: not a readable Parquet file; {HINT}"
    for read in (lambda s: s.query("SELECT count(*) FROM episodes"), lambda s: s.summary(),
                 lambda s: s.load_transitions("crawler", "cr3")):
        with pytest.raises(DamagedFileError) as err:
            read(Store(root))
        assert str(err.value) == message
    report = validate(Store(root))
    assert not report.ok
    [problem] = [p for p in report.problems if str(path) in p]
    assert problem.startswith(f"{path}: not a readable Parquet file ({DAMAGE[how][1]}")
    assert _tree(root) == before


def test_validate_fix_moves_a_damaged_batch_aside(root: Path) -> None:
    """--fix removes leftovers and moves a damaged committed batch (both its files) to
    quarantine/, never deleting it: the store is consistent after it."""
    path = _files(root, "steps")[0]
    episodes = root / "episodes" / path.relative_to(root / "steps")
    _damage(path, "truncated")
    leftover = path.parent / f".tmp-0123-{path.name}.partial"
    leftover.write_bytes(b"PAR1 half a file")
    assert validate(Store(root)).problems == [f"{path}: not a readable Parquet file (Parquet magic bytes not found in footer)"]
    report = validate(Store(root), fix=True)
    moved = [root / "quarantine" / p.relative_to(root) for p in (episodes, path)]
    assert report.ok and report.quarantined == [f"{p} -> {m}" for p, m in zip((episodes, path), moved)]
    assert report.removed == [str(leftover)] and not leftover.exists() and not path.exists()
    assert len(moved[1].read_bytes()) == 100 and moved[0].is_file()
    assert validate(Store(root), strict=True).ok


def test_a_damaged_compacted_file_stops_the_listing(root: Path) -> None:
    """The footer of a compacted episodes file says which batches it supersedes: without it no
    listing can be trusted, so every reader stops and validate reports that one problem."""
    compact(Store(root))
    [path] = _files(root, "episodes")
    _damage(path, "truncated")
    with pytest.raises(DamagedFileError, match="not a readable Parquet file; check the store"):
        Store(root).query("SELECT 1")
    assert validate(Store(root)).problems == [f"{path}: not a readable Parquet file (Parquet magic bytes not found in footer)"]


def test_compact_stops_at_a_damaged_file_and_writes_nothing(root: Path) -> None:
    path = _files(root, "episodes")[1]
    _damage(path, "truncated")
    before = _tree(root)
    with pytest.raises(DamagedFileError, match=f"{path}: not a readable Parquet file"):
        compact(Store(root))
    assert _tree(root) == before


def test_duckdb_errors_at_query_time(root: Path) -> None:
    """A file DuckDB fails to read while running a query is named; SQL errors stay SQL errors."""
    listing = Store(root).listing
    path = _files(root, "steps")[0]
    read_error = duckdb.InvalidInputException(f'Invalid Input Error: Failed to read file "{path}": LZ4 decompression failure')
    assert str(query_error(read_error, listing)) == f"{path}: not a readable Parquet file; {HINT}"
    library_error = duckdb.Error("don't know what type: \x0f")
    assert str(query_error(library_error, listing)) == (
        f"store query failed: don't know what type: (a store file may be damaged; {HINT})")
    with pytest.raises(StoreError) as err:
        Store(root).query(f"SELECT * FROM read_parquet('{path}') WHERE nope = 1")
    assert str(err.value).startswith("store query failed: Binder Error") and not isinstance(err.value, DamagedFileError)


def test_a_missing_column_is_not_damage(root: Path) -> None:
    """pyarrow raises ArrowInvalid for a column a readable file lacks: that is a schema problem."""
    path = _files(root, "steps")[0]
    table = pq.read_table(path)
    pq.write_table(table.drop_columns(["truncated"]).replace_schema_metadata(table.schema.metadata), path)
    with pytest.raises(StoreError) as err:
        Store(root).load_transitions("crawler", "cr3")
    assert str(err.value) == f"{path}: column 'truncated' is missing; {HINT}"
    assert not isinstance(err.value, DamagedFileError)


def _one_line(result: Result, expected: str) -> None:
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    assert result.output.strip().splitlines() == [expected]


@pytest.mark.parametrize("args", [["store", "info"], ["store", "query", "SELECT count(*) FROM episodes"],
                                  ["store", "query", "SELECT * FROM steps"], ["store", "compact"]])
def test_cli_damaged_file(root: Path, runner: CliRunner, args: list[str]) -> None:
    path = _files(root, "episodes")[0]
    _damage(path, "truncated")
    before = _tree(root)
    _one_line(runner.invoke(app, [*args, "--store", str(root)]), f"error: {path}: not a readable Parquet file; {HINT}")
    assert _tree(root) == before


@pytest.mark.parametrize("flags", [[], ["--strict"]])  # --fix: test_validate_fix_moves_a_damaged_batch_aside
def test_cli_validate_damaged_file(root: Path, runner: CliRunner, flags: list[str]) -> None:
    path = _files(root, "steps")[1]
    _damage(path, "empty")
    before = _tree(root)
    _one_line(runner.invoke(app, ["store", "validate", *flags, "--store", str(root)]),
              f"problem: {path}: not a readable Parquet file (Parquet file size is 0 bytes)")
    assert _tree(root) == before


READERS = [["store", "info"], ["store", "info", "--json"], ["store", "query", "SELECT 1"], ["store", "validate"],
           ["store", "validate", "--fix"], ["store", "validate", "--strict"], ["store", "compact"]]


@pytest.mark.parametrize("args", READERS)
def test_cli_no_store_at_a_missing_path(tmp_path: Path, runner: CliRunner, args: list[str]) -> None:
    missing = tmp_path / "nonexistent-store"
    _one_line(runner.invoke(app, [*args, "--store", str(missing)]),
              f"error: no store at {missing} (collect or import episodes first)")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", READERS)
def test_cli_no_store_at_a_file(tmp_path: Path, runner: CliRunner, args: list[str]) -> None:
    a_file = tmp_path / "notes.txt"
    a_file.write_text("not a store\n")
    _one_line(runner.invoke(app, [*args, "--store", str(a_file)]), f"error: no store at {a_file}: it is not a folder")
    assert list(tmp_path.iterdir()) == [a_file] and a_file.read_text() == "not a store\n"


def test_library_no_store_at_a_missing_path(tmp_path: Path) -> None:
    missing = tmp_path / "nonexistent-store"
    expected = f"no store at {missing} (collect or import episodes first)"
    for call in (lambda: Store(missing, must_exist=True), lambda: validate(Store(missing)),
                 lambda: validate(Store(missing), fix=True), lambda: compact(Store(missing))):
        with pytest.raises(StoreError) as err:
            call()
        assert str(err.value) == expected
    assert not missing.exists()


def test_writers_still_create_a_new_store(tmp_path: Path, runner: CliRunner) -> None:
    new = tmp_path / "new" / "store"
    [one] = Store(new).write_episodes(CR3, CR3.design_space.sample(seed=0), [_episode(2)])
    assert Store(new, must_exist=True).query("SELECT episode_id FROM episodes") == [{"episode_id": one}]
    empty = tmp_path / "empty"
    empty.mkdir()
    info = runner.invoke(app, ["store", "info", "--store", str(empty)])
    assert info.exit_code == 0 and f"the store {empty} holds no episodes" in " ".join(info.output.split())
    assert validate(Store(empty)).ok and list(empty.iterdir()) == []


def test_strict_lists_each_leftover_once(root: Path, runner: CliRunner) -> None:
    part = _files(root, "steps")[0].parent
    leftovers = sorted([part / ".tmp-0123-a.parquet.partial", part / ".tmp-4567-b.parquet.partial"])
    for path in leftovers:
        path.write_bytes(b"")
    report = validate(Store(root), strict=True)
    assert report.leftovers == []
    assert report.problems == [f"{p}: leftover of an interrupted write" for p in leftovers]
    result = runner.invoke(app, ["store", "validate", "--strict", "--store", str(root)])
    assert result.exit_code == 1
    for path in leftovers:
        assert result.output.count(str(path)) == 1, result.output
    assert result.output.strip().splitlines() == [f"problem: {p}: leftover of an interrupted write" for p in leftovers]
    plain = runner.invoke(app, ["store", "validate", "--store", str(root)])
    text = plain.output.replace("\n", "")  # rich wraps these lines at the runner's 80 columns
    assert plain.exit_code == 0 and all(text.count(str(p)) == 1 for p in leftovers)

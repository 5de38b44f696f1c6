"""Nothing corrupted silently: damaged steps files, damaged or missing checkpoints,
a folder in a file's place, non-finite JSON, huge and endless query results.

Every case uses a real store of real Parquet files and the real `sgmorph` commands."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner, Result

from sgmorph.config import LearningConfig
from sgmorph.morphology import get_morphology
from sgmorph.rl.models import save_model
from sgmorph.rl.sac import Specialist
from sgmorph.store import Episode, Store, validate
from sgmorph.store.files import DamagedFileError
from sgmorph_cli.app import app

CR3 = get_morphology("crawler", "cr3")
HINT = "check the store with `sgmorph store validate`"
CRC = "damaged: a page checksum does not match its data"
SHA = "damaged: its sha256 differs from the one its episodes file recorded"


def _episode(t: int, rng: np.random.Generator) -> Episode:
    f = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    return Episode(f(t, 5), f(t, 3, 2), f(t, 3), f(t), f(t, 5), f(t, 3, 2), np.zeros(t, bool), np.arange(t) == t - 1)


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """Two batches of crawler/cr3 with random values (so pages do not compress to nothing)."""
    rng = np.random.default_rng(0)
    store = Store(tmp_path / "store")
    for k in range(2):
        store.write_episodes(CR3, CR3.design_space.sample(seed=k), [_episode(300, rng) for _ in range(3)])
    return store.root


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


def _steps(root: Path) -> list[Path]:
    return sorted((root / "steps").rglob("*.parquet"))


def _flip_middle(path: Path, count: int = 2000) -> None:
    data = bytearray(path.read_bytes())
    middle = len(data) // 2 - count // 2
    data[middle:middle + count] = bytes(b ^ 0xFF for b in data[middle:middle + count])
    path.write_bytes(bytes(data))


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else b"<dir>") for p in sorted(root.rglob("*"))
            if p.name not in (".compact.lock", ".writers.lock")}


def _one_line(result: Result, expected: str, code: int = 1) -> None:
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    assert result.output.strip().splitlines() == [expected]


# -- flipped bytes in a steps file ----------------------------------------------------

def test_a_byte_flip_is_seen_by_validate_reads_and_compact(root: Path, runner: CliRunner) -> None:
    path = _steps(root)[0]
    assert len(path.read_bytes()) > 20_000  # the flip lands in data pages
    _flip_middle(path)
    before = _tree(root)
    [problem] = validate(Store(root)).problems
    assert problem.startswith(f"{path}: {CRC} (")
    _one_line(runner.invoke(app, ["store", "validate", "--store", str(root)]), f"problem: {problem}")
    with pytest.raises(DamagedFileError, match=CRC) as err:
        Store(root).load_transitions("crawler", "cr3")
    assert err.value.path == path
    for args in (["store", "query", "SELECT sum(reward) FROM steps"], ["store", "compact"]):
        _one_line(runner.invoke(app, [*args, "--store", str(root)]), f"error: {path}: {CRC}; {HINT}")
    assert _tree(root) == before  # compact merged nothing


def test_a_steps_file_rewritten_whole_is_seen_by_its_hash(root: Path, runner: CliRunner) -> None:
    """Valid Parquet with valid page checksums, other values: only the recorded sha256 tells."""
    path = _steps(root)[1]
    table = pq.read_table(path)
    pq.write_table(table.set_column(table.schema.get_field_index("reward"), "reward", pc.negate(table["reward"])), path,
                   write_page_checksum=True)
    before = _tree(root)
    assert validate(Store(root)).problems == [f"{path}: {SHA}"]
    for args in (["store", "query", "SELECT max(reward) FROM steps"], ["store", "compact"]):
        _one_line(runner.invoke(app, [*args, "--store", str(root)]), f"error: {path}: {SHA}; {HINT}")
    assert _tree(root) == before


def test_fix_quarantines_the_damaged_batch_and_the_store_is_consistent(root: Path, runner: CliRunner) -> None:
    path = _steps(root)[0]
    episodes = root / "episodes" / path.relative_to(root / "steps")
    _flip_middle(path)
    damaged = path.read_bytes()
    result = runner.invoke(app, ["store", "validate", "--fix", "--store", str(root)])
    assert result.exit_code == 0, result.output
    moved = root / "quarantine" / path.relative_to(root)
    assert moved.read_bytes() == damaged and (root / "quarantine" / episodes.relative_to(root)).is_file()
    assert not path.exists() and not episodes.exists()
    assert f"quarantined {path} -> {moved}" in result.output.replace("\n", "")
    assert runner.invoke(app, ["store", "validate", "--strict", "--store", str(root)]).exit_code == 0
    assert len(Store(root).load_transitions("crawler", "cr3")) == 900  # the other batch


def test_reads_before_the_damage_are_unchanged(root: Path) -> None:
    """A query that does not name the steps view is not held up by a damaged steps file."""
    _flip_middle(_steps(root)[0])
    assert Store(root).query("SELECT count(*) AS n FROM episodes") == [{"n": 6}]


# -- registered checkpoints ----------------------------------------------------------

def _register(root: Path) -> Path:
    config = LearningConfig.from_dict({"sac": {"hidden": [8]}})
    store = Store(root)
    model_id = save_model(store, "specialist", Specialist(9, 3, config.sac),
                          {"family": "crawler", "morphology": "cr3"}, config)
    [row] = store.models()
    assert set(json.loads(row["extra"])["checkpoint_sha256"]) == {"model.json", "weights.safetensors"}
    return root / row["path"], model_id


def test_a_truncated_checkpoint_is_a_problem(root: Path, runner: CliRunner) -> None:
    folder, model_id = _register(root)
    assert validate(Store(root)).ok
    weights = folder / "weights.safetensors"
    weights.write_bytes(weights.read_bytes()[:-100])
    [problem] = validate(Store(root)).problems
    assert problem.startswith(f"{weights}: weights of model {model_id} are incomplete or damaged (")
    _one_line(runner.invoke(app, ["store", "validate", "--store", str(root)]), f"problem: {problem}")


def test_a_changed_checkpoint_is_a_problem(root: Path) -> None:
    folder, model_id = _register(root)
    meta = folder / "model.json"
    meta.write_text(meta.read_text().replace('"specialist"', '"generalist"'))
    assert validate(Store(root)).problems == [
        f"{meta}: sha256 differs from the one recorded when model {model_id} was registered "
        "(the file is damaged or was replaced)"]


def test_a_deleted_checkpoint_is_a_problem(root: Path, runner: CliRunner) -> None:
    folder, model_id = _register(root)
    shutil.rmtree(folder)
    _one_line(runner.invoke(app, ["store", "validate", "--store", str(root)]),
              f"problem: {folder}: checkpoint of model {model_id} is missing")


def test_a_checkpoint_registered_without_a_hash_is_noted(root: Path) -> None:
    folder = root / "checkpoints" / "old"
    shutil.copytree(_register(root)[0], folder)
    Store(root).register_model({"kind": "specialist", "path": "checkpoints/old", "model_id": "old",
                                "checkpoint_sha256": None})
    report = validate(Store(root))
    assert report.ok and report.notes == [f"{folder}: model old was registered without a hash (older sgmorph): "
                                          "its files are present and complete, changes to them cannot be detected"]


# -- JSON without NaN -----------------------------------------------------------------

def test_json_has_null_for_nan_and_infinity(root: Path, runner: CliRunner) -> None:
    sql = "SELECT 'nan'::double AS a, 'inf'::double AS b, '-inf'::float AS c, [1.5, 'nan'::double] AS d"
    result = runner.invoke(app, ["store", "query", sql, "--json", "--store", str(root)])
    assert result.exit_code == 0, result.output

    def refuse(name: str) -> None:
        raise ValueError(f"not standard JSON: {name}")

    assert json.loads(result.stdout, parse_constant=refuse) == [{"a": None, "b": None, "c": None, "d": [1.5, None]}]


# -- big and endless query results -----------------------------------------------------

def test_the_table_view_is_capped_and_says_how_many_rows_are_left_out(root: Path, runner: CliRunner) -> None:
    sql = "SELECT frame_index, reward FROM steps"
    result = runner.invoke(app, ["store", "query", sql, "--limit", "25", "--store", str(root)])
    assert result.exit_code == 0, result.output
    assert result.output.strip().splitlines()[-1] == (
        "1775 more rows not shown (1800 in all; raise --limit, or use --json or --csv PATH for every row)")
    assert sum(line.startswith("│") for line in result.output.splitlines()) == 25  # rows (the header has ┃)
    default = runner.invoke(app, ["store", "query", "SELECT * FROM range(2500)", "--store", str(root)])
    assert "1500 more rows not shown (2500 in all;" in default.output
    everything = runner.invoke(app, ["store", "query", sql, "--json", "--store", str(root)])
    assert len(json.loads(everything.stdout)) == 1800


def test_csv_has_every_row_and_is_written_atomically(root: Path, runner: CliRunner, tmp_path: Path) -> None:
    out = tmp_path / "rows.csv"
    sql = "SELECT episode_id, frame_index, action, terminated FROM steps ORDER BY episode_id, frame_index"
    result = runner.invoke(app, ["store", "query", sql, "--csv", str(out), "--store", str(root)])
    assert result.exit_code == 0 and result.output.strip() == f"wrote 1800 rows to {out}"
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 1800 and rows[0]["frame_index"] == "0" and rows[0]["terminated"] == "false"
    assert len(json.loads(rows[0]["action"])) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rows.csv", "store"]  # no temporary file left
    failed = runner.invoke(app, ["store", "query", "SELECT nonsense FROM steps", "--csv", str(tmp_path / "x.csv"),
                                 "--store", str(root)])
    assert failed.exit_code == 1 and not (tmp_path / "x.csv").exists()


def test_a_query_stops_at_its_timeout(root: Path, runner: CliRunner, tmp_path: Path) -> None:
    endless = "SELECT sum(a.range * b.range) FROM range(100000000) a, range(100000000) b"
    for extra in ([], ["--json"], ["--csv", str(tmp_path / "x.csv")]):
        _one_line(runner.invoke(app, ["store", "query", endless, "--timeout", "0.5", *extra, "--store", str(root)]),
                  "error: store query stopped: it ran longer than its timeout of 0.5 s")
    assert not (tmp_path / "x.csv").exists()
    assert runner.invoke(app, ["store", "query", "SELECT 1", "--timeout", "nan", "--store", str(root)]).exit_code == 2


# -- a folder where a Parquet file belongs -----------------------------------------------

@pytest.mark.parametrize("table", ["episodes", "steps"])
def test_a_folder_in_place_of_a_file_is_one_line(root: Path, runner: CliRunner, table: str) -> None:
    path = sorted((root / table).rglob("*.parquet"))[0]
    path.unlink()
    path.mkdir()
    _one_line(runner.invoke(app, ["store", "info", "--store", str(root)]),
              f"error: {path}: a folder, not a Parquet file; {HINT}")
    _one_line(runner.invoke(app, ["store", "validate", "--store", str(root)]),
              f"problem: {path}: a folder, not a Parquet file")
    assert runner.invoke(app, ["store", "validate", "--fix", "--store", str(root)]).exit_code == 0
    assert (root / "quarantine" / path.relative_to(root)).is_dir()
    assert runner.invoke(app, ["store", "validate", "--strict", "--store", str(root)]).exit_code == 0


def test_compact_refuses_a_store_with_damage_even_where_it_has_nothing_to_merge(tmp_path: Path,
                                                                                runner: CliRunner) -> None:
    """One batch per morphology: nothing to merge, and still compact must not say `ok` over damage."""
    rng = np.random.default_rng(1)
    store = Store(tmp_path / "store")
    store.write_episodes(CR3, CR3.design_space.sample(seed=0), [_episode(300, rng) for _ in range(3)])
    (path,) = _steps(store.root)
    _flip_middle(path)
    before = _tree(store.root)
    _one_line(runner.invoke(app, ["store", "compact", "--store", str(store.root)]), f"error: {path}: {CRC}; {HINT}")
    assert _tree(store.root) == before

"""`store query` is read-only: a statement check and DuckDB's external-access lock, each tested."""

from __future__ import annotations

import json
from pathlib import Path

import duckdb
import numpy as np
import pytest
from typer.testing import CliRunner

from sgmorph.errors import StoreError
from sgmorph.morphology import get_morphology
from sgmorph.store import Episode, Store
from sgmorph.store.catalog import check_read_only, open_catalog
from sgmorph_cli.app import app

CR3 = get_morphology("crawler", "cr3")


@pytest.fixture
def store(tmp_path: Path) -> Store:
    s = Store(tmp_path / "store")
    t, n = 4, 3
    z = np.zeros
    ep = Episode(z((t, 5)), z((t, n, 2)), z((t, n)), np.arange(t), z((t, 5)), z((t, n, 2)), z(t, bool), z(t, bool) | True)
    s.write_episodes(CR3, CR3.design_space.sample(seed=0), [ep])
    return s


REFUSED = [
    ("DELETE FROM episodes", "DELETE"),
    ("INSERT INTO episodes SELECT * FROM episodes", "INSERT"),
    ("UPDATE episodes SET policy = 'x'", "UPDATE"),
    ("COPY episodes TO 'out.csv'", "COPY"),
    ("ATTACH 'other.duckdb' AS other", "ATTACH"),
    ("INSTALL httpfs", "INSTALL/LOAD"),
    ("LOAD httpfs", "INSTALL/LOAD"),
    ("CREATE TABLE t AS SELECT 1", "CREATE"),
    ("DROP VIEW steps", "DROP"),
    ("SET enable_external_access = true", "SET"),
    ("SELECT 1; DELETE FROM episodes", "exactly one statement"),
]


@pytest.mark.parametrize("sql,word", REFUSED)
def test_statement_check_refuses_writes(store: Store, sql: str, word: str) -> None:
    with pytest.raises(StoreError, match=word):
        store.query(sql)
    assert store.query("SELECT count(*) AS n FROM episodes") == [{"n": 1}]


@pytest.mark.parametrize("sql", [
    "COPY (SELECT 1) TO '/tmp/sgmorph-should-not-exist.csv'",
    "ATTACH '/tmp/sgmorph-should-not-exist.duckdb' AS x",
    "INSTALL httpfs",
    "SELECT * FROM read_csv('/etc/hostname')",
])
def test_external_access_is_off_even_without_the_statement_check(store: Store, sql: str) -> None:
    con = open_catalog(store.listing)
    with pytest.raises(duckdb.PermissionException):
        con.execute(sql)
    assert not Path("/tmp/sgmorph-should-not-exist.csv").exists()
    assert con.execute("SELECT count(*) FROM steps").fetchall() == [(4,)]


def test_selects_that_touch_files_outside_the_store_are_refused(store: Store, tmp_path: Path) -> None:
    outside = tmp_path / "outside.csv"
    outside.write_text("a\n1\n")
    with pytest.raises(StoreError, match="may only read the store"):
        store.query(f"SELECT * FROM read_csv('{outside}')")
    with pytest.raises(StoreError, match="may only read the store"):
        store.query(f"SELECT * FROM glob('{tmp_path}/*')")


def test_read_only_statements_pass() -> None:
    con = duckdb.connect(":memory:")
    for sql in ["SELECT 1", "WITH a AS (SELECT 1) SELECT * FROM a", "EXPLAIN SELECT 1", "DESCRIBE steps",
                "SUMMARIZE episodes"]:
        check_read_only(sql, con)


def test_cli_query_json_and_refusal(store: Store) -> None:
    runner = CliRunner()
    ok = runner.invoke(app, ["store", "query", 'SELECT episode_id, "return", created_at FROM episodes',
                             "--json", "--store", str(store.root)])
    assert ok.exit_code == 0, ok.output
    [row] = json.loads(ok.stdout)
    assert row["return"] == 6.0 and row["created_at"].endswith("+00:00")
    refused = runner.invoke(app, ["store", "query", "DELETE FROM episodes", "--store", str(store.root)])
    assert refused.exit_code == 1
    assert "read-only: DELETE statements are refused" in refused.output
    assert "Traceback" not in refused.output


def test_cli_info_validate_compact(store: Store) -> None:
    runner = CliRunner()
    root = str(store.root)
    info = runner.invoke(app, ["store", "info", "--json", "--store", root])
    [row] = json.loads(info.stdout)
    assert (row["family"], row["morphology"], row["episodes"], row["steps"], row["sources"]) == ("crawler", "cr3", 1, 4, ["sim"])
    table = runner.invoke(app, ["store", "info", "--store", root])
    assert "crawler/cr3" in table.stdout and "[sim]" in table.stdout
    assert runner.invoke(app, ["store", "validate", "--store", root]).exit_code == 0
    assert runner.invoke(app, ["store", "compact", "--store", root]).exit_code == 0
    [steps] = (store.root / "steps").rglob("*.parquet")
    steps.write_bytes(b"not parquet")
    bad = runner.invoke(app, ["store", "validate", "--store", root])
    assert bad.exit_code == 1 and str(steps) in bad.output

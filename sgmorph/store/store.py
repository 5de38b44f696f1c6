"""The experience store: one folder of immutable Parquet files (docs/store.md).

    store = Store("sgmorph-store")
    ids = store.write_episodes(morphology, design, [episode, ...])
    t = store.load_transitions("crawler", "cr3")
    rows = store.query("SELECT morphology, count(*) FROM episodes GROUP BY ALL")
"""

from __future__ import annotations

import json
import time
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence, TypeVar

import duckdb
import numpy as np
import pyarrow as pa

import sgmorph
from sgmorph.errors import StoreError
from sgmorph.morphology import Morphology, design_id
from sgmorph.morphology.graph import body_conflict, identity_hash
from sgmorph.morphology.resolve import body_difference
from sgmorph.store.catalog import open_catalog, query_error, run_query, sql_str, write_csv
from sgmorph.store.checkpoints import HASH_KEY, checkpoint_sha256
from sgmorph.store.episode import Episode, batch_tables, morphology_table
from sgmorph.store.files import (
    META_STEPS_SHA256,
    file_name,
    file_sha256,
    new_batch_id,
    partition_dir,
    read_parquet,
    write_parquet_atomic,
    writers_lock,
)
from sgmorph.store.labels import label_rows, training_labels
from sgmorph.store.listing import Listing, Partition, list_store
from sgmorph.measures import best_episodic_return, evaluation_return
from sgmorph.store.provenance import DEFAULT_PURPOSE, EVALUATION, PURPOSE_SQL, check_purpose
from sgmorph.store.schema import table_schema
from sgmorph.store.settings import read_settings

T = TypeVar("T")
SUMMARY_GROUPS = ("design", "policy")

if TYPE_CHECKING:  # torch is imported only when training data is loaded (fast CLI start)
    from sgmorph.store.loading import Transitions


def spec_hash(morphology: Morphology) -> str:
    """Hash of the body's identity (Morphology.identity: every field that changes the physics or
    the generalist's inputs); the store names a morphology's file by it."""
    return identity_hash(morphology.identity())


class Store:
    """A store rooted at `root` (created on first write). Reads see the files committed when the
    store was first read; `refresh()` lists again (every write refreshes).

    `must_exist=True` (commands that only read or maintain a store) raises StoreError unless
    `root` is a folder, so that a mistyped path is an error rather than an empty store."""

    def __init__(self, root: str | Path, must_exist: bool = False) -> None:
        self.root = Path(root)
        self._listing: Listing | None = None
        self._con: duckdb.DuckDBPyConnection | None = None
        if must_exist:
            self.check_exists()

    def __repr__(self) -> str:
        return f"Store({str(self.root)!r})"

    # -- listing ---------------------------------------------------------------------------

    def check_exists(self) -> None:
        """Raise StoreError unless the root is a folder (a store something was written to)."""
        if not self.root.exists():
            raise StoreError(f"no store at {self.root} (collect or import episodes first)")
        if not self.root.is_dir():
            raise StoreError(f"no store at {self.root}: it is not a folder")

    @property
    def listing(self) -> Listing:
        if self._listing is None:
            if self.root.exists() and not self.root.is_dir():
                raise StoreError(f"{self.root}: is not a folder")
            self._listing = list_store(self.root)
        return self._listing

    def refresh(self) -> None:
        """Forget the listing and the catalog so the next read sees newly committed files."""
        self._listing = None
        if self._con is not None:
            self._con.close()
            self._con = None

    def snapshot(self) -> str:
        """Id of the set of committed files (save it with a checkpoint to name its data)."""
        return self.listing.snapshot_id

    def _partition(self, family: str, morphology_id: str) -> tuple[Partition, int]:
        part = self.listing.partitions.get((family, morphology_id))
        if part is None or not part.batches:
            raise StoreError(f"the store {self.root} holds no episodes of {family}/{morphology_id}")
        if not part.morphology_files:
            raise StoreError(f"{self.root}: {family}/{morphology_id} has episodes but no morphologies file")
        table = read_parquet(part.morphology_files[0])  # one row: read whole, a missing column is not damage
        return part, int(table["dof"][0].as_py())

    # -- writing ---------------------------------------------------------------------------

    def _ensure_morphology(self, morphology: Morphology) -> None:
        folder = partition_dir(self.root, "morphologies", morphology.family, morphology.id)
        digest = spec_hash(morphology)
        path = folder / f"m{digest}-v{table_schema('morphologies').major}.parquet"
        if path.exists():
            return
        others = sorted(folder.glob("m*-v*.parquet")) if folder.is_dir() else []
        if others:  # one written before identities hashes differently: the same body is accepted
            row = read_parquet(others[0]).to_pylist()[0]
            difference = body_difference({**row, "morphology": morphology.id}, morphology)
            if difference is not None:
                raise StoreError(body_conflict(morphology.family, morphology.id, difference, f"the store {self.root}"))
            return
        try:
            write_parquet_atomic(path, morphology_table(morphology, digest))
        except StoreError:
            if not path.exists():  # a concurrent writer committing the same morphology is fine
                raise

    def write_episodes(self, morphology: Morphology, design: Sequence[float] | np.ndarray,
                       episodes: Sequence[Episode]) -> list[str]:
        """Commit episodes of one robot (G, ξ) as one batch; return their episode ids.

        Steps file first, episodes file last: the batch is visible only when both are complete.
        Their provenance is recorded as the store's settings say (sgmorph.store.settings).
        Raises StoreError (and writes nothing) if an episode has a wrong shape or bad values.
        """
        if not episodes:
            return []
        x = morphology.validate_design(design)
        batch = new_batch_id()
        steps, meta, ids = batch_tables(morphology, x, list(episodes), batch, read_settings(self.root)["provenance"])
        name = file_name(batch, table_schema("steps").major)
        with writers_lock(self.root, exclusive=False):
            self._ensure_morphology(morphology)
            steps_path = partition_dir(self.root, "steps", morphology.family, morphology.id) / name
            write_parquet_atomic(steps_path, steps)
            write_parquet_atomic(partition_dir(self.root, "episodes", morphology.family, morphology.id) / name, meta,
                                 {META_STEPS_SHA256: file_sha256(steps_path).encode()})
        self.refresh()
        return ids

    def _append(self, table_name: str, rows: list[dict[str, Any]]) -> None:
        schema = table_schema(table_name)
        known = {c.name for c in schema.columns}
        now = time.time_ns()
        prepared = []
        for row in rows:
            out = {k: v for k, v in row.items() if k in known and k not in ("extra", "metrics", "config")}
            out.setdefault("created_at", now)
            out.setdefault("sgmorph_version", sgmorph.__version__)
            for key in ("metrics", "config"):
                if key in known:
                    out[key] = json.dumps(row.get(key, {}), sort_keys=True, default=str)
            out["extra"] = json.dumps({k: v for k, v in row.items() if k not in known}, sort_keys=True, default=str)
            missing = [c.name for c in schema.columns if not c.nullable and out.get(c.name) is None]
            if missing:
                raise StoreError(f"{table_name} row is missing {', '.join(missing)}")
            prepared.append(out)
        try:
            table = pa.Table.from_pylist(prepared, schema=schema.arrow_schema())
        except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
            raise StoreError(f"{table_name} rows do not fit the schema: {exc}") from None
        with writers_lock(self.root, exclusive=False):
            write_parquet_atomic(self.root / table_name / file_name(new_batch_id(), schema.major), table)
        self.refresh()

    def register_model(self, record: dict[str, Any]) -> str:
        """Append a checkpoint record (kind and path required; model_id made if absent); return its id.

        The sha256 of the checkpoint's files is recorded with it (`store validate` checks them)."""
        record = {"model_id": f"m{new_batch_id()}", **record}
        checkpoint = self.root / str(record.get("path"))
        if HASH_KEY not in record and record.get("path") and checkpoint.exists():
            record[HASH_KEY] = checkpoint_sha256(checkpoint)
        self._append("models", [record])
        return str(record["model_id"])

    def models(self) -> list[dict[str, Any]]:
        """Registered checkpoints, oldest first."""
        return self.query("SELECT * FROM models ORDER BY created_at, model_id")

    def append_proposals(self, rows: list[dict[str, Any]]) -> str:
        """Append the ranked designs of one propose run; return its proposal_set id.

        Each row needs rank, family, morphology, dof, design, params, score; design_id is derived.
        """
        pset = next((r["proposal_set"] for r in rows if "proposal_set" in r), f"p{new_batch_id()}")
        full = []
        for r in rows:
            row = {**r, "proposal_set": pset, "design_id": design_id(np.asarray(r["design"]))}
            row["params"] = json.dumps(r.get("params", {}), sort_keys=True)
            full.append(row)
        self._append("proposals", full)
        return pset

    # -- reading ---------------------------------------------------------------------------

    def query(self, sql: str, timeout: float | None = None) -> list[dict[str, Any]]:
        """Rows of one read-only SQL statement over the five views (StoreError otherwise),
        stopped with StoreError after `timeout` seconds."""
        return self._run(sql, lambda reader: reader.read_all().to_pylist(), timeout)

    def query_table(self, sql: str, timeout: float | None = None) -> pa.Table:
        """The rows of a query as one Arrow table (for many rows: no Python objects per value)."""
        return self._run(sql, lambda reader: reader.read_all(), timeout)

    def query_head(self, sql: str, limit: int, timeout: float | None = None) -> tuple[list[dict[str, Any]], int]:
        """(the first `limit` rows, the number of all rows) of a query: the rest are counted, not kept."""
        def head(reader: pa.RecordBatchReader) -> tuple[list[dict[str, Any]], int]:
            rows: list[dict[str, Any]] = []
            total = 0
            for batch in reader:
                rows += batch.slice(0, max(0, limit - len(rows))).to_pylist()
                total += batch.num_rows
            return rows, total

        return self._run(sql, head, timeout)

    def query_csv(self, sql: str, path: str | Path, timeout: float | None = None) -> int:
        """Write every row of a query to the CSV file `path` (atomically); return the row count."""
        return self._run(sql, lambda reader: write_csv(reader, Path(path)), timeout)

    def _run(self, sql: str, consume: Callable[[pa.RecordBatchReader], T], timeout: float | None) -> T:
        for attempt in range(3):  # run_query refuses what is not read-only, with the catalog's parser
            try:
                if self._con is None:
                    self._con = open_catalog(self.listing)
                return run_query(self._con, self.listing, sql, consume, timeout)
            except (duckdb.IOException, FileNotFoundError) as exc:
                if attempt == 2:  # not a compaction then: a file that cannot be read, or bad SQL
                    if isinstance(exc, FileNotFoundError):
                        raise StoreError(f"{exc.filename}: removed while the query read the store; run it again") from None
                    raise query_error(exc, self.listing) from None
                self.refresh()  # a compaction removed files of our listing
        raise AssertionError("unreachable")

    def load_transitions(self, family: str, morphology_id: str, design_ids: Sequence[str] | None = None,
                         source: str | None = None, since: datetime | int | None = None,
                         until: datetime | int | None = None, purpose: str | None = DEFAULT_PURPOSE) -> Transitions:
        """All stored transitions of one morphology as torch tensors, optionally filtered by
        design ids, source ('sim'/'lab'), creation time (since ≤ created_at < until) and
        purpose (one of PURPOSES; default training, so evaluation episodes are left out; None:
        every episode)."""
        from sgmorph.store.loading import load_partition

        part, dof = self._partition(family, morphology_id)
        return load_partition(part, dof, design_ids=design_ids, source=source, since=since, until=until,
                              purpose=None if purpose is None else check_purpose(purpose))

    def start_states(self, family: str, morphology_id: str, design_ids: Sequence[str] | None = None,
                     source: str | None = None, since: datetime | int | None = None,
                     until: datetime | int | None = None, purpose: str | None = DEFAULT_PURPOSE) -> tuple[Any, Any]:
        """Step-0 observations (s0_global [E, 5], s0_nodes [E, N, 2]) of all stored episodes of
        one graph, whatever their design (the s0 of the design objective); filters as in
        load_transitions (evaluation episodes are left out unless purpose is given or None)."""
        from sgmorph.store.loading import start_states_of

        part, dof = self._partition(family, morphology_id)
        return start_states_of(part, dof, design_ids=design_ids, source=source, since=since, until=until,
                               purpose=None if purpose is None else check_purpose(purpose))

    def morphologies(self, family: str | None = None) -> list[dict[str, Any]]:
        """One dict per stored morphology: family, morphology, dof, designs, episodes, steps."""
        where = "" if family is None else f"WHERE e.family = {sql_str(family)}"
        return self.query(
            "SELECT e.family, e.morphology, any_value(m.dof) AS dof, count(DISTINCT e.design_id) AS designs, "
            "count(*) AS episodes, sum(e.num_steps)::BIGINT AS steps FROM episodes e "
            f"LEFT JOIN morphologies m USING (family, morphology) {where} GROUP BY ALL ORDER BY ALL"
        )

    def morphology_rows(self, family: str | None = None) -> list[dict[str, Any]]:
        """Rows of the morphologies table (of one family), newest first: the graphs and the
        family specs from which sgmorph.morphology.find_family knows a family by name."""
        where = "" if family is None else f"WHERE family = {sql_str(family)}"
        return self.query(f"SELECT * FROM morphologies {where} ORDER BY created_at DESC, morphology")

    def designs(self, family: str, morphology_id: str) -> list[dict[str, Any]]:
        """One dict per stored design of a morphology, as summary() has it (design_id, design,
        episodes, steps, mean and best training return, evaluation return, sources), best mean
        training return first."""
        return self._design_rows(f"WHERE family = {sql_str(family)} AND morphology = {sql_str(morphology_id)}")

    def labels(self, family: str, morphology_id: str | None = None, training: bool = False) -> list[dict[str, Any]]:
        """The evaluated designs of a family (of one graph), from the `labels` view
        (sgmorph.store.labels): family, morphology, design_id, design, budget, evaluation_return,
        evaluations, sources, kind. training=True adds a label from the training episodes of
        each design without evaluation episodes (kind "training"). Ordered by graph and design."""
        where = f"WHERE family = {sql_str(family)}"
        if morphology_id is not None:
            where += f" AND morphology = {sql_str(morphology_id)}"
        rows = label_rows(self.query(f"SELECT * FROM labels {where} ORDER BY morphology, design_id, budget"))
        if training:
            rows += training_labels(self._design_rows(where), {r["design_id"] for r in rows})
        return sorted(rows, key=lambda r: (r["morphology"], r["design_id"], r["kind"]))

    def summary(self, by: str = "design") -> list[dict[str, Any]]:
        """Per morphology and design (by="design") or per morphology and policy (by="policy":
        the provenance's policy kind and model id, and the purpose): episodes, steps, mean and
        best return, sources (store info)."""
        if by not in SUMMARY_GROUPS:
            raise StoreError(f"store info groups by one of {', '.join(SUMMARY_GROUPS)}, not {by!r}")
        if by == "policy":
            return self.query(
                "SELECT family, morphology, coalesce(json_extract_string(provenance, '$.policy.kind'), policy) AS policy, "
                "json_extract_string(provenance, '$.policy.model_id') AS model_id, "
                f"{PURPOSE_SQL} AS purpose, "
                'count(*) AS episodes, sum(num_steps)::BIGINT AS steps, avg("return") AS mean_return, '
                'max("return") AS max_return, list(DISTINCT source ORDER BY source) AS sources FROM episodes '
                "GROUP BY ALL ORDER BY family, morphology, policy, model_id NULLS FIRST, purpose"
            )
        return self._design_rows("")

    def _design_rows(self, where: str) -> list[dict[str, Any]]:
        """Per family, morphology and design of the episodes `where` selects: episodes, steps, the
        mean and best return of its training episodes (best: the paper's best episodic return),
        its evaluation return and number of evaluation episodes (sgmorph.measures), sources."""
        rows = self.query(
            "SELECT family, morphology, design_id, any_value(design) AS design, count(*) AS episodes, "
            f"sum(num_steps)::BIGINT AS steps, list(\"return\") FILTER ({PURPOSE_SQL} <> '{EVALUATION}') AS trained, "
            f"list(\"return\") FILTER ({PURPOSE_SQL} = '{EVALUATION}') AS evaluated, "
            f"list(DISTINCT source ORDER BY source) AS sources FROM episodes {where} GROUP BY ALL"
        )
        out = []
        for r in rows:
            trained, evaluated = r.pop("trained") or [], r.pop("evaluated") or []
            out.append({**r, "mean_return": float(np.mean(trained)) if trained else None,
                        "best_return": best_episodic_return(trained) if trained else None,
                        "evaluation_return": evaluation_return(evaluated) if evaluated else None,
                        "evaluations": len(evaluated)})
        return sorted(out, key=lambda r: (r["family"], r["morphology"],
                                          -(r["mean_return"] if r["mean_return"] is not None else -np.inf),
                                          r["design_id"]))

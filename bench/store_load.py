"""Load transitions of one morphology into torch tensors (target: 1,000,000 in <= 1 s).

    python -m bench.store_load [--transitions 1000000] [--episodes-per-batch 100] [--repeats 5]

Writes hc6 (6-DoF) episodes of 600 steps in batches, then times Store.load_transitions
from a fresh Store (listing, both tables, filters, design per row, tensors) before and
after `store compact`. Reference in the same run: pyarrow.parquet.read_table of the same
steps files (columns only, no tensors; with and without page checksum verification, which
Store.load_transitions does) and DuckDB fetching them as numpy. Also: Store.query over the
steps view, which first checks every steps file's page checksums, against the same SQL on
plain DuckDB.
"""

from __future__ import annotations

import shutil

import duckdb
import pyarrow.parquet as pq

from bench.args import arguments
from bench.store_common import filled_store, median_time, scratch_folder
from sgmorph.store import Store, compact
from sgmorph.store.loading import STEP_COLUMNS


def main() -> None:
    args = arguments(__doc__, transitions=1_000_000, episodes_per_batch=100, repeats=5)
    tmp = scratch_folder()
    root = tmp / "store"
    filled_store(root, args.transitions, args.episodes_per_batch)

    def load() -> int:
        t = Store(root).load_transitions("halfcheetah", "hc6")
        return len(t)

    def plain_arrow(verify: bool = False) -> None:
        for path in Store(root).listing.partitions[("halfcheetah", "hc6")].steps:
            pq.read_table(path, columns=list(STEP_COLUMNS), page_checksum_verification=verify)

    sql = "SELECT avg(reward) AS r, count(*) AS n FROM steps"

    def query() -> None:
        Store(root).query(sql)

    def plain_query() -> None:
        files = [str(p) for p in Store(root).listing.partitions[("halfcheetah", "hc6")].steps]
        duckdb.sql(sql.replace("steps", f"read_parquet({files})")).fetchall()

    def plain_duckdb() -> None:
        files = [str(p) for p in Store(root).listing.partitions[("halfcheetah", "hc6")].steps]
        cols = ", ".join(f'"{c}"' for c in STEP_COLUMNS)
        duckdb.sql(f"SELECT {cols} FROM read_parquet({files})").fetchnumpy()

    n = load()
    files = len(Store(root).listing.partitions[("halfcheetah", "hc6")].steps)
    for label in (f"{files} batch files", "after compact"):
        ours, times = median_time(load, args.repeats)
        arrow, _ = median_time(plain_arrow, args.repeats)
        checked, _ = median_time(lambda: plain_arrow(verify=True), args.repeats)
        ddb, _ = median_time(plain_duckdb, args.repeats)
        ours_q, _ = median_time(query, args.repeats)
        plain_q, _ = median_time(plain_query, args.repeats)
        print(f"{n} transitions of halfcheetah/hc6, {label}:")
        print(f"  Store.load_transitions -> torch: {ours:.3f} s median of {args.repeats} "
              f"({', '.join(f'{t:.3f}' for t in times)}); {n / ours:,.0f} transitions/s")
        print(f"  plain pyarrow read_table: {arrow:.3f} s, verifying page checksums {checked:.3f} s "
              f"(x{checked / arrow:.2f}); plain duckdb fetchnumpy: {ddb:.3f} s")
        print(f"  Store.query {sql!r} (checksums checked first): {ours_q:.3f} s; plain duckdb: {plain_q:.3f} s "
              f"(x{ours_q / plain_q:.2f})")
        compact(Store(root))
    shutil.rmtree(tmp)


if __name__ == "__main__":
    main()

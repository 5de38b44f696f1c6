"""Load transitions of one morphology into torch tensors (issue 3: 1,000,000 in <= 1 s).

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

import argparse
import shutil
import tempfile
from pathlib import Path

import duckdb
import pyarrow.parquet as pq

from bench.store_common import HC6, fill, median_time
from sgmorph.store import Store, compact
from sgmorph.store.loading import STEP_COLUMNS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--transitions", type=int, default=1_000_000)
    ap.add_argument("--episodes-per-batch", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="sgmorph-bench-"))
    root = tmp / "store"
    per_design = args.episodes_per_batch
    designs = -(-args.transitions // (600 * per_design))
    fill(Store(root), HC6, designs, per_design, 600, args.episodes_per_batch)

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

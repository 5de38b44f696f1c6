"""Store write throughput, 6-DoF transitions (target: >= 500,000 transitions/s).

    python -m bench.store_write [--episodes-per-batch 10 100] [--steps 600] [--batches 20] [--repeats 5]

Times Store.write_episodes (shape checks, Arrow tables, Parquet with lz4, fsync, rename,
fsync of the folder; steps then episodes file) on pre-generated episodes, for batches of
the given sizes. Reference in the same run: pyarrow.parquet.write_table of the same steps
tables with the same Parquet settings (page checksums too), but no checks, episodes file,
sha256 of the steps file, fsync or rename (the floor of any Parquet writer; the difference
is the price of validation and durability).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

import pyarrow.parquet as pq

from bench.store_common import HC6, episodes, median_time
from sgmorph.morphology import design_id
from sgmorph.store import Store
from sgmorph.store.episode import batch_tables
from sgmorph.store.files import COMPRESSION, ROW_GROUP_SIZE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes-per-batch", type=int, nargs="+", default=[10, 100])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--batches", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    design = HC6.design_space.sample(seed=0)
    for per_batch in args.episodes_per_batch:
        data = [episodes(HC6, per_batch, args.steps, seed=b) for b in range(args.batches)]
        rows = per_batch * args.steps * args.batches
        tmp = Path(tempfile.mkdtemp(prefix="sgmorph-bench-"))

        def store_run() -> None:
            root = tmp / "store"
            shutil.rmtree(root, ignore_errors=True)
            store = Store(root)
            for eps in data:
                store.write_episodes(HC6, design, eps)

        tables = [batch_tables(HC6, design, eps, "0")[0] for eps in data]

        def plain_run() -> None:
            for k, t in enumerate(tables):
                pq.write_table(t, tmp / f"plain-{k}.parquet", compression=COMPRESSION, row_group_size=ROW_GROUP_SIZE,
                               use_dictionary=["episode_id"], write_page_checksum=True)

        ours, times = median_time(store_run, args.repeats)
        ref, _ = median_time(plain_run, args.repeats)
        print(f"{per_batch} episodes x {args.steps} steps per batch, {args.batches} batches ({rows} transitions, "
              f"{design_id(design)}):")
        print(f"  store.write_episodes: {rows / ours:,.0f} transitions/s (median of {args.repeats}: "
              f"{ours:.3f} s; all {', '.join(f'{t:.3f}' for t in times)})")
        print(f"  plain pq.write_table: {rows / ref:,.0f} transitions/s ({ref:.3f} s) — ours is {ref / ours:.0%} of it")
        shutil.rmtree(tmp)


if __name__ == "__main__":
    main()

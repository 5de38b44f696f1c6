"""Merge a store of 1,000,000 transitions into an empty one, against a plain copy of its files.

    python -m bench.store_merge [--transitions 1000000] [--episodes-per-batch 100] [--repeats 3]

Writes hc6 (6-DoF) episodes of 600 steps in batches, then times `sgmorph.store.merge.merge`
into a fresh destination (every source file checked first: steps files against their recorded
sha256, the others by page checksums; then each file copied to a temporary name, fsynced and
renamed, the folder fsynced). References in the same run: `shutil.copytree` of the same store
folder (a plain `cp -r`: no checks, its bytes maybe still in the page cache when it returns),
and the same copy with each file fsynced (durable, as the merge's files are). Target: merge
≤ 2× the plain copy.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from bench.args import arguments
from bench.store_common import filled_store, median_time, scratch_folder
from sgmorph.store import Store
from sgmorph.store.merge import merge


def main() -> None:
    args = arguments(__doc__, transitions=1_000_000, episodes_per_batch=100, repeats=3)
    tmp = scratch_folder()
    src = tmp / "store"
    store = filled_store(src, args.transitions, args.episodes_per_batch)
    batches = len(store.listing.partitions[("halfcheetah", "hc6")].steps)
    n = int(Store(src).query("SELECT sum(num_steps)::BIGINT AS n FROM episodes")[0]["n"])
    size = sum(p.stat().st_size for p in src.rglob("*") if p.is_file())
    runs = iter(range(1_000_000))

    def fresh() -> Path:
        return tmp / f"dst{next(runs)}"

    def ours() -> None:
        merge([Store(src)], Store(fresh()))

    def copy() -> None:
        shutil.copytree(src, fresh())

    def copy_synced() -> None:
        def durable(a: str, b: str) -> None:
            shutil.copyfile(a, b)
            with open(b, "rb") as f:
                os.fsync(f.fileno())

        shutil.copytree(src, fresh(), copy_function=durable)

    for fn in (ours, copy):  # warm the page cache for both
        fn()
    t_merge, merges = median_time(ours, args.repeats)
    t_copy, copies = median_time(copy, args.repeats)
    t_synced, _ = median_time(copy_synced, args.repeats)
    again = Store(tmp / "dst0")
    t_again, _ = median_time(lambda: merge([Store(src)], again), args.repeats)
    print(f"{n} transitions of halfcheetah/hc6 in {batches} batch files, {size / 1e6:.0f} MB:")
    print(f"  store merge into an empty store: {t_merge:.3f} s median of {args.repeats} "
          f"({', '.join(f'{t:.3f}' for t in merges)})")
    print(f"  plain copy (shutil.copytree): {t_copy:.3f} s ({', '.join(f'{t:.3f}' for t in copies)}); "
          f"each file fsynced: {t_synced:.3f} s")
    print(f"  ratio merge / plain copy: x{t_merge / t_copy:.2f}; merge / fsynced copy: x{t_merge / t_synced:.2f}")
    print(f"  merging the same store again (everything skipped): {t_again:.3f} s")
    shutil.rmtree(tmp)


if __name__ == "__main__":
    main()

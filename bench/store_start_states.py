"""Start states of one graph from a store of 100 designs x 100 episodes (target: <= 50 ms).

    python -m bench.store_start_states [--designs 100] [--episodes 100] [--steps 600] [--repeats 7]

Fills a store with hc6 episodes (one batch file per design, 600-step episodes: 6 million
transitions) and times Store.start_states from a fresh Store, before and after compact.
Reference in the same run: the same step-0 rows selected from the steps table with DuckDB
(`WHERE frame_index = 0`), what a store without start states in its episodes table must do.
"""

from __future__ import annotations

import shutil

from bench.args import arguments
from bench.store_common import HC6, fill, median_time, scratch_folder
from sgmorph.store import Store, compact


def main() -> None:
    args = arguments(__doc__, designs=100, episodes=100, steps=600, repeats=7)
    tmp = scratch_folder()
    root = tmp / "store"
    fill(Store(root), HC6, args.designs, args.episodes, args.steps, args.episodes)

    def ours() -> int:
        g, _ = Store(root).start_states("halfcheetah", "hc6")
        return int(g.shape[0])

    def via_steps() -> int:
        rows = Store(root).query('SELECT "observation.global", "observation.nodes" FROM steps WHERE frame_index = 0')
        return len(rows)

    for label in (f"{args.designs} batch files", "after compact"):
        n = ours()
        assert n == via_steps() == args.designs * args.episodes
        t, times = median_time(ours, args.repeats)
        ref, _ = median_time(via_steps, 3)
        print(f"start states of halfcheetah/hc6, {n} episodes of {args.designs} designs, {label}:")
        print(f"  Store.start_states: {t * 1000:.1f} ms median of {args.repeats} "
              f"({', '.join(f'{x * 1000:.1f}' for x in times)})")
        print(f"  reference, step-0 rows of the steps table via DuckDB: {ref * 1000:.0f} ms")
        compact(Store(root))
    shutil.rmtree(tmp)


if __name__ == "__main__":
    main()

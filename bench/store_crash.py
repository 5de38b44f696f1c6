"""Crash safety at full scale: SIGKILL `sgmorph collect` (600-step episodes, batches of 10)
at random moments, then check the store (tests/test_crash.py runs a smaller version).

    python -m bench.store_crash [--kills 50] [--store PATH] [--seed 0]

After each kill: `store validate` passes, every episode the command reported committed is
in the store, and the steps view holds exactly the episodes' num_steps rows. At the end
`store validate --fix` removes the leftovers and `--strict` passes.
"""

from __future__ import annotations

import argparse
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sgmorph.store import Store, validate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=50)
    ap.add_argument("--store", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    root = args.store or Path(tempfile.mkdtemp(prefix="sgmorph-crash-")) / "store"
    rng = random.Random(args.seed)
    reported: set[str] = set()
    leftovers = 0
    for k in range(args.kills):
        cmd = [sys.executable, "-c", "from sgmorph_cli.app import main; main()", "collect", "--env", "halfcheetah",
               "--morphology", "hc6", "--episodes", "100000", "--seed", str(k), "--flush-every", "10",
               "--store", str(root)]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        time.sleep(rng.uniform(1.0, 8.0))
        proc.send_signal(signal.SIGKILL)
        err = proc.communicate()[1]
        for line in err.splitlines(keepends=True):
            if line.startswith("committed") and line.endswith("\n"):
                reported.update(w for w in line.split()[1:] if w.count("-") == 2)
        report = validate(Store(root))
        store = Store(root)
        stored = {r["episode_id"] for r in store.query("SELECT episode_id FROM episodes")}
        steps = store.query("SELECT (SELECT count(*) FROM steps) AS rows, "
                            "(SELECT coalesce(sum(num_steps), 0)::BIGINT FROM episodes) AS expected")[0]
        ok = report.ok and reported <= stored and steps["rows"] == steps["expected"]
        leftovers += bool(report.leftovers)
        print(f"kill {k + 1}/{args.kills}: {'ok' if ok else 'FAILED'}; {len(stored)} episodes stored, "
              f"{len(reported)} reported committed, {len(report.leftovers)} leftovers", flush=True)
        if not ok:
            print("\n".join(report.problems), file=sys.stderr)
            sys.exit(1)
    fixed = validate(Store(root), fix=True)
    strict = validate(Store(root), strict=True)
    print(f"{args.kills} kills: all checks passed; {leftovers} kills left leftovers; --fix removed "
          f"{len(fixed.removed)}; strict validate {'ok' if strict.ok else 'FAILED'}")
    sys.exit(0 if strict.ok else 1)


if __name__ == "__main__":
    main()

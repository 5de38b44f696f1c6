"""CLI start-up: seconds from process start to exit of `sgmorph --help`, `sgmorph envs`, `sgmorph
store info`, `sgmorph store query`, `sgmorph train-generalist --help` and a usage error of every
command (`sgmorph CMD --no-such-flag`; `usage errors, slowest` is the largest of their
medians), against `python -c pass` in the same run (the floor of any Python command here, and
a gauge of the host's load). Each is started `--runs` times in turn, in an empty folder (so
`envs` lists the built-in families; the store commands get a store of one imported
recording). Target: ≤ 0.4 s for --help, envs, store info, store query and every usage error.

    python -m bench.cli_start [--runs 10]
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.args import arguments
from sgmorph_cli.app import COMMANDS

REPO = Path(__file__).resolve().parent.parent


def commands(store: Path) -> dict[str, list[str]]:
    sgmorph = str(Path(sys.executable).with_name("sgmorph"))
    return {
        "python -c pass": [sys.executable, "-c", "pass"],
        "sgmorph --help": [sgmorph, "--help"],
        "sgmorph envs": [sgmorph, "envs"],
        "sgmorph store info": [sgmorph, "store", "info", "--store", str(store)],
        "sgmorph store query": [sgmorph, "store", "query", "SELECT count(*) FROM steps", "--store", str(store)],
        "sgmorph train-generalist --help": [sgmorph, "train-generalist", "--help"],
    } | {f"sgmorph {name} --no-such-flag": [sgmorph, name, "--no-such-flag"] for name in COMMANDS}


def seconds(argv: list[str], cwd: Path) -> float:
    start = time.perf_counter()
    subprocess.run(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - start


def main() -> None:
    args = arguments(__doc__, runs=10)
    with tempfile.TemporaryDirectory() as tmp:
        cwd, store = Path(tmp), Path(tmp) / "store"
        subprocess.run([str(Path(sys.executable).with_name("sgmorph")), "import", str(REPO / "datasets" / "hc3b-run.csv"),
                        "--mapping", str(REPO / "datasets" / "csv.mapping.yaml"), "--store", str(store)],
                       cwd=cwd, stdout=subprocess.DEVNULL, check=True)
        runs = commands(store)
        times: dict[str, list[float]] = {name: [] for name in runs}
        load = [os.getloadavg()[0]]
        for _ in range(args.runs):  # in turn, so that load from other processes hits all alike
            for name, argv in runs.items():
                times[name].append(seconds(argv, cwd))
        load.append(os.getloadavg()[0])
    med = {k: round(statistics.median(v), 3) for k, v in times.items()}
    med["usage errors, slowest"] = max(v for k, v in med.items() if k.endswith("--no-such-flag"))
    print(json.dumps({"runs": args.runs, "load_average": load, "median_s": med,
                      "over_python_pass_s": {k: round(v - med["python -c pass"], 3) for k, v in med.items()},
                      "all_s": {k: [round(x, 3) for x in v] for k, v in times.items()}}, indent=2))


if __name__ == "__main__":
    main()

"""Rounds, as a lab works: propose → train (verify's budget) → add to the store → propose again.

    python -m bench.rounds --bench out/advice-bench/b10 --out out/rounds/b10 [--methods q,gp,auto,random]
                           [--rounds 3] [--resume-updates 500] [--workers 2]

Each method starts from its own copy of a benchmark store (bench/labelled.py) and its
generalist. A round of a learned method runs `sgmorph propose --advisor METHOD --top 7` (one
design per graph), trains the 7 proposals from scratch with verify's budget (the benchmark's
trainings: sgmorph.design.training.train_and_evaluate, cached by design so methods that
propose the same design share it), and merges their episodes, training and evaluation ones,
into the method's store, as `sgmorph verify --keep` does; their evaluation returns are then
labels of the next round. Before rounds 2 and 3 the generalist goes on with
`train-generalist --resume --iterations N` on the grown store (q, hybrid and auto). `random`
is random search at the same number of trainings: round r takes the r-th of the benchmark's
uniform labelled designs of each graph (already trained).

Per method and round the result gives every proposal's evaluation return, the best so far
(over the method's trainings), and the proposals' wins against each arm of controls of their
graph, by proposal (sgmorph.design.stats.compare_by_proposal): the benchmark's uniform and
near-data labelled designs (random designs near the stored ones: what a lab would otherwise
build) and its best stored design, all trained as the proposals are.
`--summary` recomputes the arms of a finished run's rounds.json and prints them; `--pool RUN
...` pools finished runs on several stores (their `--out`): wins by proposal over all of them,
each store's best against random search's, and the graphs where a method beat the best stored
design:

    python -m bench.rounds --pool out/rounds/b10 out/rounds/b11 out/rounds/b12
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from bench.ranking import group_mean_interval
from sgmorph.design.stats import compare_by_proposal
from sgmorph.design.training import Budget, TrainingJob, body_hash, execute_training
from sgmorph.jobs import run_jobs
from sgmorph.morphology import load_family
from sgmorph.outputs import write_text_atomic
from sgmorph.store import Store
from sgmorph.store.merge import merge

FAMILY = "halfcheetah"
LEARNED = ("q", "gp", "hybrid", "auto")
TRAINING_SEED = 0


def sgmorph(*args: str) -> Any:
    """Run an sgmorph command with --json; its parsed output (a failure stops the benchmark)."""
    done = subprocess.run([str(Path(sys.executable).with_name("sgmorph")), *args, "--json"], capture_output=True,
                          text=True)
    if done.returncode != 0:
        raise SystemExit(f"sgmorph {' '.join(args)}: {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout)


def train(jobs_folder: Path, store: Path, designs: list[dict[str, Any]], workers: int) -> list[dict[str, Any]]:
    """Each design ({morphology, design}) trained and evaluated once (cached): their results."""
    family = load_family(FAMILY)
    jobs = [TrainingJob(str(jobs_folder), str(store), FAMILY, d["morphology"], body_hash(family.morphology(d["morphology"])),
                        tuple(d["design"]), TRAINING_SEED, Budget()) for d in designs]
    todo = {j.key: j for j in jobs if not j.result_path.exists()}
    jobs_folder.mkdir(parents=True, exist_ok=True)
    for event in run_jobs(list(todo.values()), execute_training, workers=workers):
        if event["event"] == "end" and event["state"] != "finished":
            raise SystemExit(f"training {event['run']} failed: {event.get('error')}")
    return [json.loads(j.result_path.read_text()) | {"job": str(jobs_folder / j.key)} for j in jobs]


def control_arms(results: list[dict[str, Any]], labels: list[list[dict[str, Any]]],
                 keys: list[Any] | None = None) -> dict[str, Any]:
    """The proposals against each arm of controls of their graph, by proposal: the benchmark's
    uniform and near-data labelled designs, and its best stored design (all trained as the
    proposals are). `labels[k]` are the labels of result k's benchmark store; `keys` name the
    proposals (default: their index)."""
    arms: dict[str, Any] = {}
    for arm in ("uniform", "near-data", "best-stored"):
        proposal, proposed, control = [], [], []
        for k, (r, bench_labels) in enumerate(zip(results, labels, strict=True)):
            graph = [x for x in bench_labels if x["morphology"] == r["morphology"]]
            if arm == "best-stored":
                chosen = [best_stored(graph)]
            else:
                chosen = [x for x in graph if x["kind"] == arm]
            for x in chosen:
                proposal.append(keys[k] if keys else k)
                proposed.append(r["achieved"])
                control.append(x["achieved"])
        arms[arm] = compare_by_proposal(proposal, proposed, control).to_json()
    return arms


def best_stored(graph: list[dict[str, Any]]) -> dict[str, Any]:
    """The label of a graph's best stored design."""
    return max((x for x in graph if x["kind"] == "stored"), key=lambda x: x["achieved"])


def run_method(method: str, bench: Path, out: Path, rounds: int, resume_updates: int, workers: int) -> list[dict]:
    """The rounds of one method on one benchmark store: a row per round."""
    labels = json.loads((bench / "labels.json").read_text())["labels"]
    store = out / method / "store"
    if method != "random" and not store.exists():
        shutil.copytree(bench / "store", store)
    tried: list[dict[str, Any]] = []
    rows = []
    for r in range(1, rounds + 1):
        if method == "random":
            uniform: dict[str, list[dict]] = {}
            for label in labels:
                if label["kind"] == "uniform":
                    uniform.setdefault(label["morphology"], []).append(label)
            results = [graph[r - 1] for graph in uniform.values()]
        else:
            if r > 1 and method != "gp":
                sgmorph("train-generalist", "--env", FAMILY, "--resume", "--iterations", str(resume_updates),
                        "--store", str(store), "--threads", "1")
            proposed = sgmorph("propose", "--env", FAMILY, "--top", "7", "--advisor", method, "--seed", str(r),
                               "--store", str(store), "--threads", "1")
            results = train(out / "jobs", store, proposed, workers)
            merge([Store(res["job"]) for res in results], Store(store))
        tried += results
        rows.append({"method": method, "round": r, "trainings": len(tried),
                     "achieved": [float(x["achieved"]) for x in results],
                     "designs": [{"morphology": x["morphology"], "design": x["design"]} for x in results],
                     "best": float(max(x["achieved"] for x in tried)),
                     "arms": control_arms(results, [labels] * len(results))})
        print(json.dumps({k: rows[-1][k] for k in ("method", "round", "best")}), flush=True)
    return rows


def summary(bench: Path, rounds_json: Path) -> list[dict[str, Any]]:
    """Per method and round of a finished run: trainings, best so far, and the win rate with its
    interval against each arm (control_arms)."""
    labels = json.loads((bench / "labels.json").read_text())["labels"]
    out = []
    for method, rows in json.loads(rounds_json.read_text())["methods"].items():
        for row in rows:
            results = [{"morphology": d["morphology"], "achieved": a} for d, a in zip(row["designs"], row["achieved"])]
            arms = control_arms(results, [labels] * len(results))
            out.append({"method": method, "round": row["round"], "trainings": row["trainings"], "best": row["best"],
                        **{arm: [a["win_rate"], a["win_rate_interval"], a["pairs"]] for arm, a in arms.items()}})
    return out


def pooled(runs: list[Path]) -> list[dict[str, Any]]:
    """Per method and round, over the finished runs (`<run>/rounds.json`, one per benchmark
    store): the proposals' wins against each arm by proposal, pooled; each store's best so far
    and its ratio to random search's best at the same trainings; and in how many (store, graph)
    groups the best design the method has trained of the graph beats its best stored design,
    with an interval from resampling the groups."""
    missing = [str(run) for run in runs if not (run / "rounds.json").exists()]
    if missing:
        raise SystemExit(f"no finished rounds (rounds.json) in {', '.join(missing)}")
    done = [json.loads((run / "rounds.json").read_text()) for run in runs]
    labels = [json.loads((Path(d["bench"]) / "labels.json").read_text())["labels"] for d in done]
    out = []
    for method in done[0]["methods"]:
        for r in range(1, done[0]["rounds"] + 1):
            results, keys, per, ratios, ahead = [], [], [], [], []
            for s, (d, bench_labels) in enumerate(zip(done, labels)):
                rows = d["methods"][method][:r]
                row = rows[-1]
                for k, (design, achieved) in enumerate(zip(row["designs"], row["achieved"])):
                    results.append({"morphology": design["morphology"], "achieved": achieved})
                    keys.append((s, k))
                    per.append(bench_labels)
                if "random" in d["methods"]:
                    ratios.append(row["best"] / d["methods"]["random"][r - 1]["best"])
                tried: dict[str, float] = {}
                for earlier in rows:
                    for design, achieved in zip(earlier["designs"], earlier["achieved"]):
                        tried[design["morphology"]] = max(achieved, tried.get(design["morphology"], -np.inf))
                ahead += [best > best_stored([x for x in bench_labels if x["morphology"] == graph])["achieved"]
                          for graph, best in tried.items()]
            arms = control_arms(results, per, keys)
            out.append({"method": method, "round": r, "stores": len(done), "trainings_per_store": row["trainings"],
                        "best": [d["methods"][method][r - 1]["best"] for d in done],
                        "best_over_random": ratios, "ahead_of_best_stored": [int(sum(ahead)), len(ahead)],
                        "ahead_of_best_stored_interval": group_mean_interval(ahead),
                        **{arm: {k: a[k] for k in ("pairs", "wins", "win_rate", "win_rate_interval")}
                           for arm, a in arms.items()}})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bench", type=Path)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--pool", type=Path, nargs="+", help="finished runs (their --out) to pool over stores")
    parser.add_argument("--summary", action="store_true", help="recompute the arms of <out>/rounds.json, print them")
    parser.add_argument("--methods", default="q,gp,auto,random")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--resume-updates", type=int, default=500)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    if args.pool:
        print(json.dumps(pooled(args.pool), indent=1))
        return
    if args.bench is None or args.out is None:
        parser.error("--bench and --out are required (or --pool RUN ...)")
    if args.summary:
        print(json.dumps(summary(args.bench, args.out / "rounds.json"), indent=1))
        return
    methods = [m for m in args.methods.split(",") if m]
    for m in methods:
        if m not in (*LEARNED, "random"):
            parser.error(f"--methods: {m!r} is not one of {', '.join((*LEARNED, 'random'))}")
    result = {"bench": str(args.bench), "rounds": args.rounds,
              "methods": {m: run_method(m, args.bench, args.out, args.rounds, args.resume_updates, args.workers)
                          for m in methods}}
    write_text_atomic(args.out / "rounds.json", json.dumps(result, indent=1))
    best = {m: [row["best"] for row in rows] for m, rows in result["methods"].items()}
    print(json.dumps({"best_after_each_round": best}, indent=1))


if __name__ == "__main__":
    main()

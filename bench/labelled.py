"""The labelled-design benchmark: stores whose designs are evaluated, made once, reused by every lever.

    python -m bench.labelled build --seed 10 --out out/advice-bench/b10 [--workers 2]
    python -m bench.labelled check --seed 10 --out out/advice-bench/b10   # rebuilt labels == committed ones
    python -m bench.labelled store --seed 10 --out out/advice-bench/b10 [--generalist 1500]  # stored designs only, committed labels
    python -m bench.labelled subset --seed 10 --out out/advice-bench/b10 --designs 2 --episodes 16 --dest DIR

A benchmark store (in the spirit of Design-Bench: fixed data, a fixed oracle) holds, for every
HalfCheetah graph:

- **stored designs** (`--stored`, 4): uniform random designs, each trained from scratch with
  verify's budget (sgmorph.design.training.Budget: 8 episodes of 150 steps with 32 SAC updates
  after each, then 3 deterministic evaluation episodes). Their episodes (training and
  evaluation) are merged into `<out>/store`: the experience a lab has before it asks for
  advice, and the data a generalist is trained on.
- **labelled designs**: the stored ones plus `--uniform` (4) uniform random designs and
  `--near` (4) near-data designs (within the trust radius of a random stored design, drawn as
  verify's near-data controls are: sgmorph.design.region.near_stored), each trained the same
  way with its own job store. Their evaluation returns are the labels; they never enter the
  store's experience.

Every training is a verify job (sgmorph.design.training.train_and_evaluate), repeatable to the
digit on one CPU (not across CPUs: see `store_only`). The labels, with the early (first 40
steps) and late (after step 100) parts of the evaluation episodes and the discounted return
from rest, are written to `<out>/labels.json` and committed as
`bench/advice-labels/b<seed>.json`; `check` retrains and compares (on the CPU that built
them); `store` rebuilds the store from them on any CPU. A generalist is trained on the store by the sgmorph command itself:

    sgmorph train-generalist --env halfcheetah --iterations 1500 --seed <seed> --store <out>/store
"""

from __future__ import annotations

import argparse
import json
import shutil
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from sgmorph.design.region import near_stored
from sgmorph.design.training import Budget, TrainingJob, body_hash, execute_training
from sgmorph.jobs import run_jobs
from sgmorph.morphology import Morphology, design_id, load_family
from sgmorph.outputs import write_text_atomic
from sgmorph.store import Store
from sgmorph.store.merge import merge
from sgmorph.store.provenance import EVALUATION, PURPOSE_SQL

FAMILY = "halfcheetah"
LABELS = Path(__file__).parent / "advice-labels"
EARLY_STEPS = 40
"""The part of an episode a γ = 0.975 score weighs most: ~1/(1 − γ) steps."""
LATE_FROM = 100
GAMMA = 0.975
TRUST_RADIUS = 0.25
TRAINING_SEED = 0


def graph_rng(seed: int, morphology: Morphology, what: str) -> np.random.Generator:
    """The generator of one benchmark's designs of one kind for one graph."""
    return np.random.default_rng([seed, zlib.crc32(morphology.id.encode()), zlib.crc32(what.encode())])


def near_data(morphology: Morphology, stored: np.ndarray, count: int, seed: int) -> list[np.ndarray]:
    """`count` designs within the trust radius of a random stored design each, drawn as the
    advisor's trust-region swarm and verify's near-data controls are (sgmorph.design.region.
    near_stored: uniform noise of up to the radius per parameter)."""
    rng = graph_rng(seed, morphology, "near-data")
    space = morphology.design_space
    out = []
    for _ in range(count):
        centre = space.normalise(stored[rng.integers(len(stored))][None])
        unit = near_stored(centre, TRUST_RADIUS, np.random.default_rng(int(rng.integers(2**31))))
        out.append(space.denormalise(unit)[0])
    return out


def plan(seed: int, stored: int, uniform: int, near: int) -> list[dict[str, Any]]:
    """Every design of a benchmark: graph, kind (stored, uniform, near-data) and values."""
    rows = []
    for morphology in load_family(FAMILY).morphologies:
        space = morphology.design_space
        kept_rng = graph_rng(seed, morphology, "stored")
        kept = [space.sample(seed=kept_rng) for _ in range(stored)]
        drawn = graph_rng(seed, morphology, "uniform")
        designs = ([("stored", d) for d in kept] + [("uniform", space.sample(seed=drawn)) for _ in range(uniform)]
                   + [("near-data", d) for d in near_data(morphology, np.array(kept), near, seed)])
        rows += [{"morphology": morphology.id, "kind": kind, "design": [float(v) for v in d]} for kind, d in designs]
    return rows


def episode_parts(job_store: Path) -> dict[str, float]:
    """Means over a training's evaluation episodes: the return of the first EARLY_STEPS steps,
    of the steps from LATE_FROM on, and the discounted return from rest (γ = GAMMA); and the
    best return of its training episodes (what a label from training episodes would be)."""
    store = Store(job_store)
    trained = store.query(f"SELECT max(\"return\") AS best FROM episodes WHERE {PURPOSE_SQL} <> '{EVALUATION}'")
    rows = store.query(
        f"SELECT s.episode_id, s.frame_index, s.reward FROM steps s JOIN episodes e USING (episode_id) "
        f"WHERE {PURPOSE_SQL.replace('provenance', 'e.provenance')} = '{EVALUATION}' ORDER BY s.episode_id, s.frame_index")
    per: dict[str, list[tuple[int, float]]] = {}
    for r in rows:
        per.setdefault(str(r["episode_id"]), []).append((int(r["frame_index"]), float(r["reward"])))
    early, late, discounted = [], [], []
    for steps in per.values():
        t = np.array([i for i, _ in steps])
        r = np.array([v for _, v in steps])
        early.append(float(r[t < EARLY_STEPS].sum()))
        late.append(float(r[t >= LATE_FROM].sum()))
        discounted.append(float(np.sum(r * GAMMA ** t)))
    return {"early_return": float(np.mean(early)), "late_return": float(np.mean(late)),
            "discounted_return": float(np.mean(discounted)), "train_best_return": float(trained[0]["best"])}


def train_labels(out: Path, designs: list[dict[str, Any]], workers: int) -> list[dict[str, Any]]:
    """Train `designs` (rows of `plan`) under `<out>/jobs` (finished trainings are kept and
    skipped) and merge the stored ones' episodes into `<out>/store`; their labels, in order."""
    budget = Budget()
    folder = out / "jobs"
    jobs = {}
    family = load_family(FAMILY)
    for d in designs:
        job = TrainingJob(str(folder), str(out / "store"), FAMILY, d["morphology"],
                          body_hash(family.morphology(d["morphology"])), tuple(d["design"]), TRAINING_SEED, budget)
        d["key"] = job.key
        jobs.setdefault(job.key, job)
    todo = [j for j in jobs.values() if not j.result_path.exists()]
    folder.mkdir(parents=True, exist_ok=True)
    for event in run_jobs(todo, execute_training, workers=workers):
        if event["event"] == "end":
            state = event["state"] if event["state"] == "finished" else f"failed: {event.get('error')}"
            print(f"{event['run']}: {state}", flush=True)
    labels = []
    for d in designs:
        result = json.loads(jobs[d["key"]].result_path.read_text())
        labels.append({"family": FAMILY, "morphology": d["morphology"], "kind": d["kind"], "design": d["design"],
                       "design_id": design_id(np.asarray(d["design"])), "seed": TRAINING_SEED,
                       "achieved": result["achieved"], "eval_returns": result["eval_returns"],
                       "train_mean_return": result["train_mean_return"],
                       **episode_parts(folder / d["key"])})
    kept = [folder / d["key"] for d in designs if d["kind"] == "stored"]
    merge([Store(p) for p in kept], Store(out / "store"))
    return labels


def build(out: Path, seed: int, stored: int, uniform: int, near: int, workers: int) -> list[dict[str, Any]]:
    """Train every design of the benchmark, make `<out>/store` and write `<out>/labels.json`;
    the labels."""
    labels = train_labels(out, plan(seed, stored, uniform, near), workers)
    document = {"seed": seed, "budget": Budget().__dict__, "stored": stored, "uniform": uniform, "near": near,
                "host": host(), "labels": labels}
    write_text_atomic(out / "labels.json", json.dumps(document, indent=1))
    return labels


def store_only(out: Path, seed: int, workers: int, strict: bool = False) -> dict[str, Any]:
    """Rebuild a benchmark from its committed labels, training only its stored designs (a third
    of the trainings): `<out>/store` as `build` makes it, and `<out>/labels.json` the committed
    file. Enough for `bench.advice`, `bench.rounds` and `subset` of stored designs.

    On a CPU with the instruction sets of the one that built the labels (`host` in the file) the
    retrained stored designs give their committed labels to the digit. On another, oneDNN and
    MKL round differently, training is chaotic and they differ as two training seeds do: the
    result says how much, `strict` makes that a failure, and the committed labels stay the
    oracle (a label is one training's measurement of a design, on the host that made it)."""
    document = load_labels(seed)
    stored = [dict(r) for r in document["labels"] if r["kind"] == "stored"]
    if (out / "store").exists():
        raise SystemExit(f"{out / 'store'} exists; remove it first")
    again = train_labels(out, stored, workers)
    gaps = [abs(a["achieved"] - b["achieved"]) for a, b in zip(again, stored)]
    same = sum(g == 0.0 for g in gaps)
    if strict and same != len(stored):
        raise SystemExit(f"{out}: {len(stored) - same} of {len(stored)} stored designs did not retrain to their labels "
                         f"(built on: {document.get('host', 'an unrecorded host')}; here: {host()})")
    write_text_atomic(out / "labels.json", json.dumps(document | {"rebuilt_on": host(), "rebuilt_stored": again},
                                                      indent=1))
    return {"out": str(out), "stored": len(stored), "identical": same,
            "median_abs_difference": float(np.median(gaps)), "labels": len(document["labels"]),
            "built_on": document.get("host"), "here": host()}


def train_generalist(store: Path, seed: int, updates: int) -> None:
    """The benchmark store's generalist, by the sgmorph command a lab runs (one torch thread, so
    that it is repeatable)."""
    from bench.rounds import sgmorph

    sgmorph("train-generalist", "--env", FAMILY, "--iterations", str(updates), "--seed", str(seed),
            "--store", str(store), "--threads", "1")


def host() -> str:
    """The CPU a training ran on, as far as its float rounding goes: model and vector extensions."""
    import platform
    import re

    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    model = re.search(r"model name\s*:\s*(.*)", text)
    flags = re.search(r"flags\s*:\s*(.*)", text)
    vector = sorted({f for f in (flags.group(1).split() if flags else []) if f.startswith(("avx", "amx", "fma"))})
    return f"{model.group(1).strip() if model else platform.processor() or platform.machine()}; {' '.join(vector)}"


def job_folder(out: Path, morphology: Morphology, design: list[float]) -> Path:
    """The job store of one labelled design's training: named by its job key, or, in benchmarks
    built before the key held the family and body identity (b10, b11, b12), by graph and design."""
    key = TrainingJob("", "", FAMILY, morphology.id, body_hash(morphology), tuple(design), TRAINING_SEED, Budget()).key
    for name in (key, f"{morphology.id}-{design_id(np.asarray(design))}-s{TRAINING_SEED}"):
        if (out / "jobs" / name).is_dir():
            return out / "jobs" / name
    raise SystemExit(f"{out}: no training of {morphology.id} design {design_id(np.asarray(design))}")


def subset(out: Path, dest: Path, designs: int, episodes: int) -> dict[str, Any]:
    """The lever "designs per graph at the same episodes per graph": a store at `dest` holding,
    for every graph, `designs` of the benchmark's labelled designs (its stored designs first,
    then its uniform ones) and `episodes` training episodes between them, `episodes // designs`
    of each design's, evenly spaced over its training (so early and late experience alike).
    Made from the benchmark's finished trainings: nothing is trained again."""
    from sgmorph.store.edit import delete

    if dest.exists():
        raise SystemExit(f"{dest} exists; remove it first")
    document = json.loads((out / "labels.json").read_text())
    per = episodes // designs
    if not 1 <= per <= document["budget"]["episodes"]:
        raise SystemExit(f"{episodes} episodes over {designs} designs is {per} per design; "
                         f"a training has {document['budget']['episodes']}")
    family = load_family(FAMILY)
    parts, scratch = [], dest.with_name(dest.name + ".parts")
    for graph in dict.fromkeys(r["morphology"] for r in document["labels"]):
        mine = [r for r in document["labels"] if r["morphology"] == graph]
        chosen = ([r for r in mine if r["kind"] == "stored"] + [r for r in mine if r["kind"] == "uniform"])[:designs]
        if len(chosen) < designs:
            raise SystemExit(f"{graph} has {len(chosen)} stored and uniform designs, not {designs}")
        for r in chosen:
            trained = job_folder(out, family.morphology(graph), r["design"])
            copy = scratch / trained.name
            shutil.copytree(trained, copy)
            store = Store(copy)
            trained = [e["episode_id"] for e in store.query(
                f"SELECT episode_id FROM episodes WHERE {PURPOSE_SQL} <> '{EVALUATION}' ORDER BY seed")]
            keep = {trained[i] for i in np.linspace(0, len(trained) - 1, per).round().astype(int)}
            drop = [e for e in store.query("SELECT episode_id FROM episodes") if e["episode_id"] not in keep]
            if drop:
                ids = ", ".join(f"'{e['episode_id']}'" for e in drop)
                delete(store, f"episode_id IN ({ids})")
            parts.append(Store(copy))
    merge(parts, Store(dest))
    shutil.rmtree(scratch)
    kept = Store(dest).query("SELECT morphology, count(DISTINCT design_id) AS designs, count(*) AS episodes "
                             "FROM episodes GROUP BY ALL ORDER BY ALL")
    return {"dest": str(dest), "designs": designs, "episodes": episodes, "graphs": kept}


def load_labels(seed: int) -> dict[str, Any]:
    """The committed labels of benchmark `seed` (bench/advice-labels/b<seed>.json)."""
    path = LABELS / f"b{seed}.json"
    if not path.exists():
        known = ", ".join(sorted(p.stem[1:] for p in LABELS.glob("b*.json")))
        raise SystemExit(f"no committed labels of benchmark {seed} ({path}); committed: {known}")
    return json.loads(path.read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=["build", "check", "store", "subset"])
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--stored", type=int, default=4, help="stored designs per graph")
    parser.add_argument("--uniform", type=int, default=4, help="uniform labelled designs per graph")
    parser.add_argument("--near", type=int, default=4, help="near-data labelled designs per graph")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--strict", action="store_true", help="store: fail unless the stored designs retrain to the digit")
    parser.add_argument("--generalist", type=int, default=0,
                        help="store: then train the store's generalist with this many updates (seeded by --seed)")
    parser.add_argument("--designs", type=int, default=4, help="subset: designs per graph")
    parser.add_argument("--episodes", type=int, default=16, help="subset: training episodes per graph")
    parser.add_argument("--dest", type=Path, help="subset: the new store")
    args = parser.parse_args()
    if args.what == "subset":
        if args.dest is None:
            parser.error("subset needs --dest")
        print(json.dumps(subset(args.out, args.dest, args.designs, args.episodes)))
        return
    if args.what == "store":
        print(json.dumps(store_only(args.out, args.seed, args.workers, args.strict)))
        if args.generalist:
            train_generalist(args.out / "store", args.seed, args.generalist)
        return
    labels = build(args.out, args.seed, args.stored, args.uniform, args.near, args.workers)
    if args.what == "build":
        LABELS.mkdir(exist_ok=True)
        write_text_atomic(LABELS / f"b{args.seed}.json", (args.out / "labels.json").read_text())
        print(json.dumps({"out": str(args.out), "labels": len(labels)}))
        return
    committed = load_labels(args.seed)["labels"]
    same = [a["achieved"] == b["achieved"] and a["design"] == b["design"] for a, b in zip(labels, committed)]
    print(json.dumps({"labels": len(labels), "identical": int(sum(same)), "of": len(committed)}))
    if not all(same) or len(labels) != len(committed):
        raise SystemExit(1)


if __name__ == "__main__":
    main()

"""`verify`: the advisor's advice checked before anything is built.

    result = run_verify(prepare(store, VerifyRequest(controls=2, seeds=[0, 1])))

Every proposed design of a proposal set (or every given design) is trained from scratch,
with no transfer from the generalist, next to `controls` random designs of the same graph,
all under one budget (`Budget`: training episodes, SAC updates per episode, steps per
episode) and with each training seed. Each trained design is then measured by its
evaluation return (sgmorph.measures): the mean of `eval_episodes` deterministic
episodes. A pair is (proposal, one of its controls, one seed); the proposal wins a pair when
it achieves more, a tie counting half. The statistics (sgmorph.design.stats) are by
proposal, for each arm of controls (the controls' `source`), with the within-graph rank
agreement of score and achieved over every scored design.

The trainings are jobs (sgmorph.jobs): a local process pool or Ray tasks. Each job keeps its
episodes in a store of its own and writes its result file last, so a rerun skips finished
jobs and redoes the others. Job results are kept per budget under `<store>/verify/jobs/`:
the same design, seed and budget is trained once, so controls are shared by every check of
the same store and budget. A finished check is written to `<store>/verify/<id>.json`.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from sgmorph.measures import evaluation_return
from sgmorph.store.provenance import EVALUATION, TRAINING
from sgmorph.design.stats import compare_by_proposal, overall_rank_correlation, within_graph_agreement
from sgmorph.errors import SgmorphError
from sgmorph.jobs import Event, one_line, run_jobs
from sgmorph.morphology import Family, Morphology, design_id, find_family
from sgmorph.morphology.task import observation_size
from sgmorph.outputs import write_text_atomic

VERIFY_DIR = "verify"
"""Folder of a store that holds its checks: <id>.json per check, jobs/<budget>/ per training."""
ARMS = ("proposed", "control")
CONTROL_SOURCES = ("uniform", "near-data", "best-stored")
"""Where a check's controls come from, in the order its arms are reported (the first is the
check's headline)."""
EVAL_SEED_BASE = 1_000_000
"""Reset seeds of evaluation episodes start here, apart from the training episodes' seeds."""


class VerifyError(SgmorphError):
    """A check cannot start: no proposal set, a bad budget, nothing to compare."""


@dataclass(frozen=True)
class Budget:
    """What every design of a check is trained with, from scratch."""

    episodes: int = 8
    """Training episodes (the specialist acts with exploration noise and learns after each)."""
    updates: int = 32
    """SAC updates after each training episode."""
    max_steps: int = 150
    """Steps per episode, training and evaluation alike (the stated episode length)."""
    eval_episodes: int = 3
    """Deterministic evaluation episodes whose mean return is the design's evaluation return."""

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if value < 1:
                raise VerifyError(f"--{name.replace('_', '-')} must be at least 1, got {value}")

    def digest(self) -> str:
        """Short hash naming the budget (the folder of its job results)."""
        return hashlib.sha1(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:10]


@dataclass(frozen=True)
class Entry:
    """One design of a check: a proposal or a control of proposal `pair`."""

    arm: str
    pair: int
    morphology: str
    design: tuple[float, ...]
    score: float | None
    source: str = "uniform"
    """Where a control comes from (one of CONTROL_SOURCES: its arm of the statistics); "proposal"
    for a proposal."""


@dataclass(frozen=True)
class TrainingJob:
    """Train one design from scratch with one seed and evaluate it (a job of sgmorph.jobs)."""

    folder: str
    """<store>/verify/jobs/<budget digest>"""
    store: str
    family: str
    morphology: str
    design: tuple[float, ...]
    seed: int
    budget: Budget
    threads: int = 1
    device: str = "cpu"

    @property
    def key(self) -> str:
        return job_key(self.morphology, self.design, self.seed)

    @property
    def result_path(self) -> Path:
        return Path(self.folder) / f"{self.key}.json"


def job_key(morphology: str, design: Sequence[float], seed: int) -> str:
    """The name of one training: graph, design id and seed."""
    return f"{morphology}-{design_id(np.asarray(design, dtype=np.float64))}-s{seed}"


def train_and_evaluate(job: TrainingJob, report: Callable[[Event], None] | None = None) -> dict[str, Any]:
    """Train the job's design from scratch (a fresh specialist, `budget.episodes` episodes with
    `budget.updates` SAC updates after each), then run `budget.eval_episodes` deterministic
    episodes; their mean return is the design's evaluation return. The episodes go to the job's
    own store (training ones with purpose "training", evaluation ones "evaluation", with the
    budget in their provenance: a label, sgmorph.store.labels); the result file is written
    last, atomically."""
    import torch

    from sgmorph.collect import collect
    from sgmorph.config import LearningConfig
    from sgmorph.nn.device import resolve_device
    from sgmorph.rl.sac import Specialist
    from sgmorph.rl.specialist_policy import SpecialistPolicy, TrainedSpecialistPolicy
    from sgmorph.store import Store

    if job.threads > 0:
        torch.set_num_threads(job.threads)
    family = find_family(job.family, Store(job.store))
    morphology = family.morphology(job.morphology)
    x = np.asarray(job.design, dtype=np.float64)
    work = Path(job.folder) / job.key
    if work.exists():  # a job killed before its result: its episodes are redone from the start
        shutil.rmtree(work)
    store = Store(work)
    device = resolve_device(job.device)
    torch.manual_seed(job.seed)
    config = LearningConfig()
    specialist = Specialist(observation_size(morphology.dof), morphology.dof, config.sac, device)
    policy = SpecialistPolicy(specialist, job.budget.updates, job.seed)

    def tick(event: dict[str, Any]) -> None:
        if report is not None:
            report({"run": job.key, "event": "episode", "episode": event["episode"], "return": event["return"]})

    trained = collect(store, morphology, x, job.budget.episodes, policy, seed=job.seed * 1000,
                      progress=tick, flush_every=job.budget.episodes, max_steps=job.budget.max_steps, purpose=TRAINING)
    specialist.actor.eval()
    returns: list[float] = []
    acting = TrainedSpecialistPolicy(specialist, None, deterministic=True)
    acting.provenance["budget"] = asdict(job.budget)  # the label's budget (sgmorph.store.labels)
    evaluated = collect(store, morphology, x, job.budget.eval_episodes, acting, seed=EVAL_SEED_BASE + job.seed * 1000,
                        progress=lambda e: returns.append(float(e["return"])), flush_every=job.budget.eval_episodes,
                        max_steps=job.budget.max_steps, purpose=EVALUATION)
    result = {"key": job.key, "morphology": job.morphology, "design": list(job.design), "seed": job.seed,
              "achieved": evaluation_return(returns), "eval_returns": returns,
              "train_mean_return": trained["mean_return"], "steps": trained["steps"] + evaluated["steps"]}
    write_text_atomic(job.result_path, json.dumps(result, sort_keys=True))
    return result


def execute_training(job: TrainingJob, report: Callable[[Event], None]) -> Event:
    """The job as sgmorph.jobs runs it: its end event, failed with its reason on any error."""
    report({"run": job.key, "event": "start", "pid": os.getpid()})
    try:
        result = train_and_evaluate(job, report)
    except Exception as exc:  # one training's failure is its own, the others go on
        return {"run": job.key, "event": "end", "state": "failed", "error": one_line(exc)}
    return {"run": job.key, "event": "end", "state": "finished", "result": result}


@dataclass(frozen=True)
class VerifyPlan:
    """What one check trains: its designs, seeds and budget, and where it keeps them."""

    store: str
    family: str
    model_id: str | None
    proposal_set: str | None
    entries: tuple[Entry, ...]
    seeds: tuple[int, ...]
    controls: int
    control_seed: int
    budget: Budget

    @property
    def verify_id(self) -> str:
        """Names the check: the same designs, seeds and budget are the same check."""
        text = json.dumps({"entries": [asdict(e) for e in self.entries], "seeds": self.seeds,
                           "budget": asdict(self.budget), "model": self.model_id}, sort_keys=True)
        return "v" + hashlib.sha1(text.encode()).hexdigest()[:10]

    @property
    def jobs_folder(self) -> Path:
        return Path(self.store) / VERIFY_DIR / "jobs" / self.budget.digest()

    def jobs(self, threads: int = 1, device: str = "cpu") -> list[TrainingJob]:
        """One training per distinct (design, seed), in the order of the entries."""
        jobs: dict[str, TrainingJob] = {}
        for entry in self.entries:
            for seed in self.seeds:
                job = TrainingJob(str(self.jobs_folder), self.store, self.family, entry.morphology, entry.design, seed,
                                  self.budget, threads, device)
                jobs.setdefault(job.key, job)
        return list(jobs.values())


def control_designs(morphology: Morphology, count: int, control_seed: int) -> list[np.ndarray]:
    """`count` random designs of a graph, drawn from a generator seeded by (control_seed, graph):
    the controls of every proposal of that graph, and of every check with the same seed."""
    rng = np.random.default_rng([control_seed, zlib.crc32(morphology.id.encode())])
    return [morphology.design_space.sample(seed=rng) for _ in range(count)]


def plan_verify(
    store: Any,
    proposals: Sequence[dict[str, Any]],
    family: Family,
    controls: int,
    seeds: Sequence[int],
    budget: Budget,
    score: Callable[[Morphology, list[np.ndarray]], list[float]] | None = None,
    control_seed: int = 0,
    model_id: str | None = None,
    proposal_set: str | None = None,
) -> VerifyPlan:
    """The check of `proposals` (rows with morphology, design and score): each with `controls`
    random designs of its graph (control_designs), scored with `score` when given."""
    if not proposals:
        raise VerifyError("nothing to verify: give a proposal set (sgmorph propose records one) or --design values")
    if controls < 1:
        raise VerifyError(f"--controls must be at least 1, got {controls}")
    if not seeds or min(seeds) < 0:
        raise VerifyError("--seeds needs at least one seed, each 0 or more")
    entries: list[Entry] = []
    for pair, row in enumerate(proposals):
        morphology = family.morphology(str(row["morphology"]))
        x = morphology.validate_design(row["design"])
        drawn = control_designs(morphology, controls, control_seed)
        scores = score(morphology, [x, *drawn]) if score is not None else [row.get("score")] + [None] * controls
        entries.append(Entry("proposed", pair, morphology.id, tuple(float(v) for v in x),
                             None if scores[0] is None else float(scores[0]), "proposal"))
        entries += [Entry("control", pair, morphology.id, tuple(float(v) for v in d), None if s is None else float(s))
                    for d, s in zip(drawn, scores[1:])]
    return VerifyPlan(str(Path(store.root)), family.name, model_id, proposal_set, tuple(entries),
                      tuple(int(s) for s in seeds), controls, control_seed, budget)


def finished(plan: VerifyPlan) -> dict[str, dict[str, Any]]:
    """The results of the plan's trainings that have finished, by job key."""
    out = {}
    for job in plan.jobs():
        if job.result_path.exists():
            out[job.key] = json.loads(job.result_path.read_text())
    return out


def run_verify(plan: VerifyPlan, *, workers: int | None = None, ray: str | None = None, num_cpus: float = 1.0,
               num_gpus: float = 0.0, threads: int = 1, device: str = "cpu",
               on_event: Callable[[Event, int, int], None] | None = None) -> dict[str, Any]:
    """Train every design of the plan that has no result yet (local pool or Ray), then return
    the check's results (verify_results) and write them to <store>/verify/<id>.json.
    on_event(event, jobs done, jobs in all) follows each job event."""
    jobs = plan.jobs(threads, device)
    done = finished(plan)
    todo = [j for j in jobs if j.key not in done]
    failures: list[str] = []
    plan.jobs_folder.mkdir(parents=True, exist_ok=True)
    for event in run_jobs(todo, execute_training, workers=workers, ray=ray, num_cpus=num_cpus, num_gpus=num_gpus):
        if event["event"] == "end":
            if event["state"] == "finished":
                done[event["run"]] = event["result"]
            else:
                failures.append(f"{event['run']}: {event.get('error')}")
        if on_event is not None:
            on_event(event, len(done), len(jobs))
    if failures:
        raise VerifyError(f"{len(failures)} of {len(jobs)} trainings failed (a rerun redoes them): {failures[0]}")
    result = verify_results(plan, done)
    write_text_atomic(Path(plan.store) / VERIFY_DIR / f"{plan.verify_id}.json", json.dumps(result, indent=1, sort_keys=True))
    return result


def verify_results(plan: VerifyPlan, done: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The statistics of a finished check (the JSON of `verify --json`): by proposal against each
    arm of controls (its top-level figures are the first arm's), and the rank agreement of score
    and achieved (mean over seeds) over every distinct scored design."""
    achieved = {(k, seed): float(done[job_key(e.morphology, e.design, seed)]["achieved"])
                for k, e in enumerate(plan.entries) for seed in plan.seeds}
    rows = [{"arm": e.arm, "source": e.source, "pair": e.pair, "morphology": e.morphology, "design": list(e.design),
             "score": e.score, "achieved": achieved[(k, seed)], "seed": seed}
            for k, e in enumerate(plan.entries) for seed in plan.seeds]
    proposal_of = {e.pair: k for k, e in enumerate(plan.entries) if e.arm == "proposed"}
    sources = {e.source for e in plan.entries if e.arm == "control"}
    arms = {}
    for source in [s for s in CONTROL_SOURCES if s in sources] + sorted(sources - set(CONTROL_SOURCES)):
        pairs = [(e.pair, achieved[(proposal_of[e.pair], seed)], achieved[(k, seed)])
                 for k, e in enumerate(plan.entries) if e.arm == "control" and e.source == source for seed in plan.seeds]
        arms[source] = compare_by_proposal(*zip(*pairs)).to_json()
    scored = {(e.morphology, e.design): (e.score, float(np.mean([achieved[(k, s)] for s in plan.seeds])))
              for k, e in enumerate(plan.entries) if e.score is not None}
    graphs = [g for g, _ in scored]
    scores, values = [s for s, _ in scored.values()], [a for _, a in scored.values()]
    rank = within_graph_agreement(graphs, scores, values)
    spearman, spearman_interval = overall_rank_correlation(graphs, scores, values)
    return {
        "verify_id": plan.verify_id, "family": plan.family, "model_id": plan.model_id,
        "proposal_set": plan.proposal_set, "controls": plan.controls, "control_seed": plan.control_seed,
        "seeds": list(plan.seeds), "budget": asdict(plan.budget),
        **next(iter(arms.values())), "arms": arms, "rank": rank.to_json(),
        "spearman": spearman, "spearman_interval": spearman_interval.to_json(),
        "spearman_within_graph": rank.spearman, "spearman_within_graph_interval": rank.spearman_interval.to_json(),
        "designs": rows,
    }


def latest_verify(store: Any, model_id: str | None) -> dict[str, Any] | None:
    """The newest finished check of proposals scored by `model_id` in the store, if any."""
    folder = Path(store.root) / VERIFY_DIR
    if model_id is None or not folder.is_dir():
        return None
    found = []
    for path in folder.glob("v*.json"):
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(data, dict) and data.get("model_id") == model_id:
            found.append((path.stat().st_mtime, data))
    return max(found, key=lambda t: t[0])[1] if found else None


@dataclass
class VerifyRequest:
    """What `sgmorph verify` was asked: a proposal set or designs, controls, seeds and a budget."""

    family: str | None = None
    proposal_set: str | None = None
    morphology: str | None = None
    designs: list[list[float]] = field(default_factory=list)
    controls: int = 2
    """Random designs of the proposal's graph per proposal."""
    seeds: list[int] = field(default_factory=lambda: [0, 1])
    """Training seeds: every design is trained once per seed."""
    control_seed: int = 0
    budget: Budget = field(default_factory=Budget)


def proposal_rows(store: Any, proposal_set: str | None) -> tuple[str, list[dict[str, Any]]]:
    """(proposal set id, its rows in rank order): `proposal_set`, else the newest one recorded by
    `propose` (co-adaptation runs' records are not proposal sets of a user)."""
    rows = store.query("SELECT * FROM proposals ORDER BY created_at DESC, rank")
    if proposal_set is None:
        user = [r for r in rows if "run" not in json.loads(r.get("extra") or "{}")]
        if not user:
            raise VerifyError(f"the store {store.root} holds no proposal set: run `sgmorph propose` first, "
                              "or give --morphology and --design")
        proposal_set = str(user[0]["proposal_set"])
    chosen = sorted((r for r in rows if r["proposal_set"] == proposal_set), key=lambda r: r["rank"])
    if not chosen:
        raise VerifyError(f"no proposal set {proposal_set!r} in the store {store.root} (sgmorph store query "
                          "\"SELECT DISTINCT proposal_set FROM proposals\" lists them)")
    return proposal_set, chosen


def prepare(store: Any, request: VerifyRequest) -> VerifyPlan:
    """The plan of a request: the proposal set's rows (or the given designs of one graph), scored
    with the generalist that made them (or the family's latest, if there is one)."""
    from sgmorph.design.advisor import SearchSettings, score_designs

    if request.proposal_set is not None and request.designs:
        raise VerifyError("give --proposals or --design, not both")
    if request.designs:
        if request.family is None or request.morphology is None:
            raise VerifyError("--design needs --env and --morphology")
        family = find_family(request.family, store)
        rows = [{"morphology": request.morphology, "design": d} for d in request.designs]
        pset, model_id = None, _latest_generalist(store, family.name)
        settings = SearchSettings()
    else:
        pset, rows = proposal_rows(store, request.proposal_set)
        recorded = json.loads(rows[0].get("extra") or "{}").get("search")
        settings = SearchSettings.scoring(recorded)
        family = find_family(str(rows[0]["family"]), store)
        model_id = str(rows[0]["model_id"]) if rows[0].get("model_id") else None
        if request.family is not None and find_family(request.family, store).name != family.name:
            raise VerifyError(f"proposal set {pset} is of {family.name}, not of {request.family}")

    def score(morphology: Morphology, designs: list[np.ndarray]) -> list[float]:
        scored = score_designs(store, family.name, morphology.id, designs, model_id=model_id, settings=settings)
        return [float(r["score"]) for r in scored]

    return plan_verify(store, rows, family, request.controls, request.seeds, request.budget,
                       score if model_id is not None else None, request.control_seed, model_id, pset)


def _latest_generalist(store: Any, family: str) -> str | None:
    """The id of the family's newest generalist, or None (designs are then checked unscored)."""
    rows = [r for r in store.models() if r["kind"] == "generalist" and r["family"] == family]
    return str(rows[-1]["model_id"]) if rows else None

"""`verify`: the advisor's advice checked before anything is built.

    plan = prepare(store, VerifyRequest(controls=2, seeds=[0, 1]))
    result = run_verify(plan, keep=True)

Every proposed design of a proposal set (or every given design) is trained from scratch,
with no transfer from the generalist, next to controls of the same graph from each arm of
`controls_from` (sgmorph.design.controls: `controls` uniform random designs, `controls`
random designs near the stored ones, the best stored design), all under one budget
(`Budget`: training episodes, SAC updates per episode, steps per episode) and with each
training seed. Each trained design is then measured by its evaluation return
(sgmorph.measures): the mean of `eval_episodes` deterministic episodes. A pair is
(proposal, one of its controls, one seed); the proposal wins a pair when it achieves more,
a tie counting half. The statistics (sgmorph.design.stats) are by proposal, for each arm of
controls (the controls' `source`), with the within-graph rank agreement of score and
achieved over every scored design.

The trainings are jobs (sgmorph.design.training, run by sgmorph.jobs: a local process pool
or Ray tasks). Each job keeps its episodes in a store of its own and writes its result file
last, so a rerun skips finished jobs and redoes the others. Job results are kept under `<store>/verify/jobs/<training>/`,
the folder named by everything a training reads (sgmorph.design.training.training_digest:
the budget, the SAC settings, TRAINING_CODE_VERSION), each job by its family, body
(identity hash), design and seed (`job_key`): the same training is done once, so controls are shared by every check of
the same store and budget, and nothing else is. A finished check is written to
`<store>/verify/<id>.json`; with `keep`, the trainings' episodes join the store
(sgmorph.store.merge), for the next generalist and the next proposals.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from sgmorph.config import DEFAULT_TRUST_RADIUS, SACConfig
from sgmorph.design.checks import VERIFY_DIR
from sgmorph.design.controls import PROPOSAL, BestStored, best_stored, near_data_controls, uniform_designs
from sgmorph.design.request import CONTROL_ARMS, DEFAULT_CONTROL_ARMS, Budget, VerifyRequest
from sgmorph.design.settings import SearchSettings
from sgmorph.design.stats import compare_by_proposal, overall_rank_correlation, within_graph_agreement
from sgmorph.design.training import (TrainingJob, body_hash, execute_training, job_key, training_digest,
                                     training_record)
from sgmorph.errors import VerifyError
from sgmorph.jobs import Event, run_jobs
from sgmorph.morphology import Family, Morphology, find_family
from sgmorph.outputs import write_text_atomic

ARMS = ("proposed", "control")


@dataclass(frozen=True)
class Entry:
    """One design of a check: a proposal or a control of proposal `pair`."""

    arm: str
    pair: int
    morphology: str
    design: tuple[float, ...]
    score: float | None
    source: str = "uniform"
    """Where the design comes from: "proposal", or the control's arm (sgmorph.design.controls)."""


@dataclass(frozen=True)
class VerifyPlan:
    """What one check trains: its designs, seeds, budget and SAC settings, and where it keeps them."""

    store: str
    family: str
    model_id: str | None
    proposal_set: str | None
    entries: tuple[Entry, ...]
    seeds: tuple[int, ...]
    controls: int
    control_seed: int
    budget: Budget
    identities: dict[str, str]
    """Identity hash of each graph's body (body_hash), by graph id."""
    controls_from: tuple[str, ...] = DEFAULT_CONTROL_ARMS
    sac: SACConfig = field(default_factory=SACConfig)
    best_stored: tuple[BestStored, ...] = ()
    """The best-stored control of each graph, with what ranked it."""
    search: dict[str, Any] | None = None
    """The search settings the proposal set recorded (None for --design values)."""

    @property
    def verify_id(self) -> str:
        """Names the check: the same designs, seeds and trainings are the same check."""
        text = json.dumps({"entries": [asdict(e) for e in self.entries], "seeds": self.seeds,
                           "training": training_digest(self.budget, self.sac), "model": self.model_id}, sort_keys=True)
        return "v" + hashlib.sha1(text.encode()).hexdigest()[:10]

    @property
    def jobs_folder(self) -> Path:
        return Path(self.store) / VERIFY_DIR / "jobs" / training_digest(self.budget, self.sac)

    def key(self, entry: Entry, seed: int) -> str:
        """The job key of one design of the check trained with one seed."""
        return job_key(self.family, entry.morphology, self.identities[entry.morphology], entry.design, seed)

    def jobs(self, threads: int = 1, device: str = "cpu") -> list[TrainingJob]:
        """One training per distinct (design, seed), in the order of the entries."""
        jobs: dict[str, TrainingJob] = {}
        for entry in self.entries:
            for seed in self.seeds:
                job = TrainingJob(str(self.jobs_folder), self.store, self.family, entry.morphology,
                                  self.identities[entry.morphology], entry.design, seed, self.budget, self.sac,
                                  threads, device)
                jobs.setdefault(job.key, job)
        return list(jobs.values())

    def record(self) -> dict[str, Any]:
        """What the check's JSON says of its controls and trainings besides its statistics."""
        return {"controls_from": list(self.controls_from), "best_stored": [b.to_json() for b in self.best_stored],
                "search": self.search, "training": training_record(self.budget, self.sac)}


Scorer = Callable[[Morphology, list[np.ndarray], dict[str, Any]], list[float]]
"""score(graph, designs, the proposal's row) -> the designs' scores, as the proposal was scored."""


def arm_designs(morphology: Morphology, arm: str, stored: list[dict[str, Any]], controls: int, control_seed: int,
                radius: float) -> tuple[list[np.ndarray], BestStored | None]:
    """The controls of one arm for a graph (sgmorph.design.controls), and the best stored design
    for the "best-stored" arm."""
    if arm == "uniform":
        return uniform_designs(morphology, controls, control_seed), None
    if arm == "near-data":
        return near_data_controls(morphology, stored, controls, radius, control_seed), None
    best = best_stored(morphology, stored)
    return [np.asarray(best.design)], best


def plan_verify(
    store: Any,
    proposals: Sequence[dict[str, Any]],
    family: Family,
    controls: int,
    seeds: Sequence[int],
    budget: Budget,
    score: Scorer | None = None,
    control_seed: int = 0,
    model_id: str | None = None,
    proposal_set: str | None = None,
    controls_from: Sequence[str] = DEFAULT_CONTROL_ARMS,
    sac: SACConfig = SACConfig(),
    radius: float = DEFAULT_TRUST_RADIUS,
    search: dict[str, Any] | None = None,
) -> VerifyPlan:
    """The check of `proposals` (rows with morphology, design and score): each with the controls
    of its graph from every arm of `controls_from` (`controls` uniform designs, `controls` designs
    within `radius` of stored ones, the best stored design), scored with `score` when given."""
    if not proposals:
        raise VerifyError("nothing to verify: give a proposal set (sgmorph propose records one) or --design values")
    if controls < 1:
        raise VerifyError(f"--controls must be at least 1, got {controls}")
    if not seeds or min(seeds) < 0:
        raise VerifyError("--seeds needs at least one seed, each 0 or more")
    entries: list[Entry] = []
    best: dict[str, BestStored] = {}
    identities: dict[str, str] = {}
    for pair, row in enumerate(proposals):
        morphology = family.morphology(str(row["morphology"]))
        identities[morphology.id] = body_hash(morphology)
        x = morphology.validate_design(row["design"])
        stored = store.designs(family.name, morphology.id) if set(controls_from) - {"uniform"} else []
        drawn: list[tuple[str, np.ndarray]] = []
        for arm in controls_from:
            designs, b = arm_designs(morphology, arm, stored, controls, control_seed, radius)
            drawn += [(arm, d) for d in designs]
            if b is not None:
                best.setdefault(morphology.id, b)
        scores = (score(morphology, [x, *(d for _, d in drawn)], row) if score is not None
                  else [row.get("score")] + [None] * len(drawn))
        entries.append(Entry("proposed", pair, morphology.id, tuple(float(v) for v in x),
                             None if scores[0] is None else float(scores[0]), PROPOSAL))
        entries += [Entry("control", pair, morphology.id, tuple(float(v) for v in d), None if s is None else float(s), arm)
                    for (arm, d), s in zip(drawn, scores[1:])]
    return VerifyPlan(str(Path(store.root)), family.name, model_id, proposal_set, tuple(entries),
                      tuple(int(s) for s in seeds), controls, control_seed, budget, identities, tuple(controls_from),
                      sac, tuple(best.values()), search)


def finished(plan: VerifyPlan) -> dict[str, dict[str, Any]]:
    """The results of the plan's trainings that have finished, by job key."""
    out = {}
    for job in plan.jobs():
        if job.result_path.exists():
            out[job.key] = json.loads(job.result_path.read_text())
    return out


def run_verify(plan: VerifyPlan, *, workers: int | None = None, ray: str | None = None, num_cpus: float = 1.0,
               num_gpus: float = 0.0, threads: int = 1, device: str = "cpu", keep: bool = False,
               on_event: Callable[[Event, int, int], None] | None = None) -> dict[str, Any]:
    """Train every design of the plan that has no result yet (local pool or Ray), then return
    the check's results (verify_results and the plan's record) and write them to
    <store>/verify/<id>.json; with `keep`, add the trainings' episodes to the store first
    (keep_trainings; the result's `kept`). on_event(event, jobs done, jobs in all) follows
    each job event."""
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
    result = {**verify_results(plan, done), **plan.record(), "kept": keep_trainings(plan) if keep else None}
    write_text_atomic(Path(plan.store) / VERIFY_DIR / f"{plan.verify_id}.json", json.dumps(result, indent=1, sort_keys=True))
    return result


def keep_trainings(plan: VerifyPlan) -> dict[str, int]:
    """Add the episodes of the plan's trainings (training and evaluation ones) to its store with
    sgmorph.store.merge: each batch is copied atomically, and what the store holds already is
    skipped, so keeping twice adds nothing. What was added: batches, episodes, steps."""
    from sgmorph.store import Store
    from sgmorph.store.merge import merge

    report = merge([job.result_path.with_suffix("") for job in plan.jobs()], Store(plan.store))
    return {"batches": report.batches, "episodes": report.episodes, "steps": report.steps}


def verify_results(plan: VerifyPlan, done: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The statistics of a finished check (the JSON of `verify --json`): by proposal against each
    arm of controls (its top-level figures are the first arm's), and the rank agreement of score
    and achieved (mean over seeds) over every distinct scored design."""
    achieved = {(k, seed): float(done[plan.key(e, seed)]["achieved"])
                for k, e in enumerate(plan.entries) for seed in plan.seeds}
    rows = [{"arm": e.arm, "source": e.source, "pair": e.pair, "morphology": e.morphology, "design": list(e.design),
             "score": e.score, "achieved": achieved[(k, seed)], "seed": seed}
            for k, e in enumerate(plan.entries) for seed in plan.seeds]
    proposal_of = {e.pair: k for k, e in enumerate(plan.entries) if e.arm == "proposed"}
    sources = {e.source for e in plan.entries if e.arm == "control"}
    arms = {}
    for source in [s for s in CONTROL_ARMS if s in sources] + sorted(sources - set(CONTROL_ARMS)):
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


def sac_settings(overrides: Sequence[str]) -> SACConfig:
    """The SAC settings of `--set sac.NAME=VALUE` overrides (the paper's for none); any other
    section is refused, since a check's trainings read no other."""
    from sgmorph.config import load_config

    for text in overrides:
        if not text.strip().startswith("sac."):
            raise VerifyError(f"--set {text}: verify trains each design with SAC, so only sac.* settings apply")
    return load_config(None, overrides).sac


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
    with the generalist that made them (or the family's latest, if there is one), each proposal
    on the states propose scored it on (its recorded states seed, the episodes stored before
    it), near-data controls within the set's trust radius."""
    from sgmorph.design.advisor import score_designs

    if request.proposal_set is not None and request.designs:
        raise VerifyError("give --proposals or --design, not both")
    if request.designs:
        if request.family is None or request.morphology is None:
            raise VerifyError("--design needs --env and --morphology")
        family = find_family(request.family, store)
        rows = [{"morphology": request.morphology, "design": d} for d in request.designs]
        pset, model_id = None, _latest_generalist(store, family.name)
        settings, recorded = SearchSettings(), None
    else:
        pset, rows = proposal_rows(store, request.proposal_set)
        recorded = json.loads(rows[0].get("extra") or "{}").get("search")
        settings = SearchSettings.scoring(recorded)
        family = find_family(str(rows[0]["family"]), store)
        model_id = str(rows[0]["model_id"]) if rows[0].get("model_id") else None
        if request.family is not None and find_family(request.family, store).name != family.name:
            raise VerifyError(f"proposal set {pset} is of {family.name}, not of {request.family}")

    def score(morphology: Morphology, designs: list[np.ndarray], row: dict[str, Any]) -> list[float]:
        states_seed = json.loads(row.get("extra") or "{}").get("states_seed")
        scored = score_designs(store, family.name, morphology.id, designs, model_id=model_id, settings=settings,
                               states_seed=states_seed, until=row.get("created_at"))
        return [float(r["score"]) for r in scored]

    radius = (recorded or {}).get("trust_radius") or DEFAULT_TRUST_RADIUS
    return plan_verify(store, rows, family, request.controls, request.seeds, request.budget,
                       score if model_id is not None else None, request.control_seed, model_id, pset,
                       request.controls_from, request.sac, float(radius), recorded)


def _latest_generalist(store: Any, family: str) -> str | None:
    """The id of the family's newest generalist, or None (designs are then checked unscored)."""
    rows = [r for r in store.models() if r["kind"] == "generalist" and r["family"] == family]
    return str(rows[-1]["model_id"]) if rows else None

"""Many co-adaptation runs at once: the product of families × methods × seeds, each an
ordinary run of `coadapt` in its own store under one runs folder, run in a local process
pool or as Ray tasks.

    from sgmorph.coadapt import make_scale
    from sgmorph.coadapt.sweep import sweep, sweep_specs
    specs = sweep_specs(["halfcheetah"], ["sgmorph", "random"], [0, 1], "tiny", make_scale("tiny"))
    statuses = sweep("out/runs", specs)                 # local pool, one process per run
    statuses = sweep("out/runs", specs, ray="auto")     # one Ray task per run
    merge_runs("out/runs", statuses, Store("lab-store"))  # every finished run's store into one

A sweep keeps no state of its own: what a run has done is in its store, so a rerun skips the
finished runs and resumes the others exactly as `coadapt` does. Runs send their progress
events (those of `coadapt`'s progress callback) through a queue: a multiprocessing queue in
the pool, a Ray queue actor on Ray. A run that fails is reported with its reason and the
others go on.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from sgmorph.coadapt.plan import RUN_FILE, RunError, RunSpec, cycle_at, num_cycles
from sgmorph.coadapt.results import run_results
from sgmorph.coadapt.scales import Scale
from sgmorph.errors import SgmorphError, StoreError
from sgmorph.jobs import JobError, one_line, run_jobs
from sgmorph.morphology.resolve import FamilyStore, find_family
from sgmorph.store import Store
from sgmorph.store.merge import MergeReport, merge

Event = dict[str, Any]
"""{"run": run id, "event": "start" | "pretrain" | "cycle" | "episode" | "end", ...}; "end" has
"state" ("finished" or "failed") and "result" (run_results without per-cycle rows) or "error"."""


class SweepError(SgmorphError):
    """A sweep cannot start: Ray missing or unreachable, the same run listed twice."""


def sweep_specs(envs: Sequence[str], methods: Sequence[str], seeds: Sequence[int], scale_name: str, scale: Scale,
                precision: str = "auto", store: FamilyStore | None = None) -> list[RunSpec]:
    """The runs of a sweep: every family × method × seed, in that order (RunError for a bad one).
    A family is what `--env` names for every command (sgmorph.morphology.find_family: a name,
    one `store` holds, or the path of a family .json); its runs are named after it."""
    families = [find_family(env, store) for env in envs]
    specs = [RunSpec(family.name, method, scale_name, scale, seed, 0.0, precision, family)
             for family, method, seed in itertools.product(families, methods, seeds)]
    seen: set[str] = set()
    for spec in specs:
        if spec.run_id in seen:
            raise SweepError(f"run {spec.run_id} is listed twice (a family, method or seed given twice)")
        seen.add(spec.run_id)
    return specs


@dataclass
class RunStatus:
    """What the sweep knows of one run: its state (queued, running, finished, failed), the cycle
    it is in (or the designs built), episodes committed and the best episodic return so far."""

    spec: RunSpec
    cycles: int
    state: str = "queued"
    cycle: int = 0
    episodes: int = 0
    best: float | None = None
    error: str | None = None
    skipped: bool = False
    """Finished before this sweep started (nothing was run)."""
    result: dict[str, Any] | None = field(default=None, repr=False)

    @property
    def run_id(self) -> str:
        return self.spec.run_id

    def apply(self, event: Event) -> None:
        """Update from one event of the run."""
        kind = event["event"]
        if self.state in ("finished", "failed"):
            return  # the end's counts are the run's own; a late progress event says nothing new
        if kind == "start":
            self.state = "running"
        elif kind == "cycle":
            self.cycle, self.episodes = event["cycle"], self.episodes_before(event["cycle"] - 1) + event["done"]
        elif kind == "episode":
            self.episodes += 1
            self.best = event["return"] if self.best is None else max(self.best, event["return"])
        elif kind == "end":
            self.state, self.error = event["state"], event.get("error")
            if event.get("result") is not None:
                self.take(event["result"])

    def episodes_before(self, cycle: int) -> int:
        """Episodes of the cycles before `cycle` (0-based), as planned: they are committed once it starts."""
        return sum(cycle_at(self.spec, i).episodes for i in range(cycle))

    def take(self, result: dict[str, Any]) -> None:
        """Counts from a run's results (run_results)."""
        self.result = result
        self.cycle, self.episodes = result["designs_built"], result["episodes"]
        self.best = result["best"]["best_return"] if result["best"] else None

    def row(self) -> dict[str, Any]:
        """The run's JSON row (`sgmorph sweep --json`)."""
        r = self.result or {}
        return {"run_id": self.run_id, "env": self.spec.env, "method": self.spec.label, "seed": self.spec.seed,
                "scale": self.spec.scale_tag, "state": self.state, "skipped": self.skipped,
                "designs_built": r.get("designs_built", self.cycle if self.state == "finished" else None),
                "planned_cycles": self.cycles, "episodes": self.episodes, "best_return": self.best,
                "best": r.get("best"), "error": self.error}


def scan(runs: Path, spec: RunSpec) -> RunStatus:
    """The status of a run from its folder: finished, or queued with what it has done so far. A
    folder the sweep cannot read stays queued: the run itself says what is wrong with it."""
    status = RunStatus(spec, num_cycles(spec))
    if (runs / spec.run_id / RUN_FILE).exists():
        try:
            result = brief(run_results(runs / spec.run_id))
        except SgmorphError:
            return status
        status.take(result)
        if result["designs_built"] >= status.cycles:
            status.state, status.skipped = "finished", True
    return status


def brief(result: dict[str, Any]) -> dict[str, Any]:
    """run_results without the per-cycle rows (what an end event carries)."""
    return {k: v for k, v in result.items() if k != "cycles"}


@dataclass(frozen=True)
class RunJob:
    """One run of the sweep as a job of sgmorph.jobs."""

    runs: str
    spec: RunSpec
    threads: int
    device: str

    @property
    def key(self) -> str:
        return self.spec.run_id


def execute_run(job: RunJob, report: Callable[[Event], None]) -> Event:
    """Run (or resume) one run with `coadapt` on the job's device (a --device setting, resolved
    where the run runs: `auto` is that node's GPU), sending its progress to `report`; return its
    end event. Any exception fails this run only: the sweep goes on with the others."""
    from sgmorph.coadapt.loop import coadapt
    from sgmorph.nn.device import resolve_device

    spec = job.spec
    report({"run": spec.run_id, "event": "start", "pid": os.getpid()})
    try:
        result = coadapt(job.runs, spec, lambda event: report({"run": spec.run_id, **event}), job.threads,
                         resolve_device(job.device))
    except Exception as exc:  # a run's failure, whatever it is, is its row's reason
        return {"run": spec.run_id, "event": "end", "state": "failed", "error": one_line(exc)}
    return {"run": spec.run_id, "event": "end", "state": "finished", "result": brief(result)}


def sweep(runs: str | Path, specs: Sequence[RunSpec], *, workers: int | None = None, ray: str | None = None,
          num_cpus: float = 1.0, num_gpus: float = 0.0, threads: int = 1, device: str = "cpu",
          on_change: Callable[[list[RunStatus]], None] | None = None) -> list[RunStatus]:
    """Run every run of `specs` that is not finished under `runs`, in a local pool of `workers`
    processes (default: one per core) or, with `ray` ("auto" or a cluster address), as Ray tasks;
    call `on_change` with every status after each event; return the statuses in `specs` order.

    On a cluster `runs` must be a folder every node sees at the same path (a shared filesystem):
    each run's store is inside its run folder, written by whichever node runs it."""
    root = Path(runs).resolve()  # the same path on every node of a cluster
    if root.exists() and not root.is_dir():
        raise RunError(f"--runs {runs}: is a file, not a folder of runs")
    statuses = {spec.run_id: scan(root, spec) for spec in specs}
    todo = [spec for spec in specs if statuses[spec.run_id].state != "finished"]
    if on_change is not None:
        on_change(list(statuses.values()))
    jobs = [RunJob(str(root), spec, threads, device) for spec in todo]
    try:
        for event in run_jobs(jobs, execute_run, workers=workers, ray=ray, num_cpus=num_cpus, num_gpus=num_gpus):
            statuses[event["run"]].apply(event)
            if on_change is not None:
                on_change(list(statuses.values()))
    except JobError as exc:
        raise SweepError(str(exc)) from None
    return list(statuses.values())


def merge_runs(runs: str | Path, statuses: Sequence[RunStatus], into: Store) -> MergeReport:
    """Merge the store of every finished run (this sweep's and those finished before) into `into`
    (sgmorph.store.merge: what it holds already is skipped), so that one generalist can train on
    the experience of the whole sweep. StoreError, with nothing written, if none finished."""
    root = Path(runs)
    finished = [root / s.run_id for s in statuses if s.state == "finished"]
    if not finished:
        raise StoreError(f"sweep --into {into.root}: no run finished, so there is nothing to merge")
    return merge([Store(path) for path in finished], into)


def summary_results(runs: str | Path, statuses: Sequence[RunStatus]) -> list[dict[str, Any]]:
    """run_results of the sweep's runs that have episodes, for `report`'s summary."""
    root = Path(runs)
    results = []
    for status in statuses:
        if status.state != "failed" and (root / status.run_id / RUN_FILE).exists():
            result = run_results(root / status.run_id)
            if result["cycles"]:
                results.append(result)
    return results

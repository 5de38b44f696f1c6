"""Independent jobs in a local process pool or as Ray tasks, with their progress events.

`sweep` runs co-adaptation runs this way and `verify` its trainings. A job is any picklable
object with a `key` (str); `execute(job, report)` is a module-level function (the pool
starts fresh processes, which import it) that runs one job, sends its progress events to
`report` and returns its end event. Every event is a dict with "run" (the job's key) and
"event"; an end event has "event": "end" and "state" ("finished" or "failed"). A job whose
process dies without an end event fails alone; the others go on.
"""

from __future__ import annotations

import multiprocessing
import os
import queue as queue_module
import threading
import time
from typing import Any, Callable, Iterator, Protocol, Sequence

from sgmorph.errors import SgmorphError

RAY_INSTALL = "--ray needs Ray, an optional extra: pip install 'sgmorph[ray]'"

Event = dict[str, Any]
Report = Callable[[Event], None]


class Job(Protocol):
    """What the pool needs of a job: a key that names it in its events."""

    @property
    def key(self) -> str: ...


Execute = Callable[[Any, Report], Event]
"""execute(job, report) -> the job's end event."""


class JobError(SgmorphError):
    """Jobs cannot start: Ray missing or unreachable."""


def one_line(exc: BaseException) -> str:
    """An error as one line: our own errors by their message, others with their type."""
    text = " ".join(str(exc).split())
    return text if isinstance(exc, SgmorphError) else f"{type(exc).__name__}: {text}"


def default_workers() -> int:
    """One job per usable core (each job uses one torch thread)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _exit_with_parent(parent: int) -> None:
    """End this process when the one that started it is gone (killed with SIGKILL, say): an
    orphaned job would go on writing what the rerun also writes."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.1)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _pool_process(execute: Execute, job: Any, events: Any, parent: int) -> None:
    """A pool process: one job, its events and its end on the queue."""
    _exit_with_parent(parent)
    events.put(execute(job, events.put))


def run_pool(jobs: Sequence[Job], execute: Execute, workers: int) -> Iterator[Event]:
    """The jobs in at most `workers` processes at a time, one fresh process per job; yields their
    events. A process that dies without its end event (a crash, a kill) fails its job only."""
    context = multiprocessing.get_context("spawn")  # no inherited torch or DuckDB state
    events = context.Queue()
    pending, running, ended = list(jobs), {}, set()
    try:
        while pending or running:
            while pending and len(running) < workers:
                job = pending.pop(0)
                process = context.Process(target=_pool_process, args=(execute, job, events, os.getpid()),
                                          name=f"sgmorph-job-{job.key}", daemon=True)
                process.start()
                running[job.key] = process
            exited = [key for key, p in running.items() if p.exitcode is not None]
            try:  # an exited process has flushed its events: they are read before its exit is judged
                event = events.get(timeout=0.3)
                while True:
                    ended.update([event["run"]] if event["event"] == "end" else [])
                    yield event
                    event = events.get_nowait()
            except queue_module.Empty:
                pass
            for key in exited:
                process = running.pop(key)
                process.join()
                if key not in ended:
                    yield {"run": key, "event": "end", "state": "failed",
                           "error": f"its process ended without a result (exit status {process.exitcode})"}
    finally:
        for process in running.values():
            process.kill()
            process.join()


def _ray_task(execute: Execute, job: Any, events: Any) -> Event:
    """A Ray task: one job, its events to the Ray queue. They are sent without waiting for the
    queue (`Queue.put` would): Ray lends the CPU of a task that waits on another to a further
    task, so a job waiting on its events would let more jobs start than there are CPUs."""
    return execute(job, events.actor.put_nowait.remote)


def connect_ray(address: str) -> bool:
    """Join Ray: `auto` starts a local instance or joins the one `ray start` made on this machine,
    anything else is a cluster address. True when this call connected (and should disconnect)."""
    try:
        import ray
    except ImportError:
        raise JobError(RAY_INSTALL) from None
    if ray.is_initialized():
        return False
    try:
        ray.init(address=None if address == "auto" else address, log_to_driver=False, logging_level="warning")
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise JobError(f"--ray {address}: cannot join Ray ({one_line(exc)})") from None
    return True


def run_ray(jobs: Sequence[Job], execute: Execute, num_cpus: float, num_gpus: float) -> Iterator[Event]:
    """Each job as one Ray task of `num_cpus` CPUs and `num_gpus` GPUs; yields their events."""
    import ray
    from ray.exceptions import RayError
    from ray.util.queue import Empty, Queue

    events = Queue()
    task = ray.remote(_ray_task).options(num_cpus=num_cpus, num_gpus=num_gpus, max_retries=0)
    refs = {task.remote(execute, job, events): job.key for job in jobs}
    try:
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=len(refs), timeout=0.3, fetch_local=False)
            for ref in ready:  # ends first: a job's events still queued say no more than its end
                key = refs.pop(ref)
                try:
                    yield ray.get(ref)
                except RayError as exc:  # the worker died or the task could not run
                    yield {"run": key, "event": "end", "state": "failed", "error": one_line(exc)}
            try:
                yield from events.get_nowait_batch(events.size())
            except Empty:  # taken by no one else: the size only grows
                pass
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
        events.shutdown()


def run_jobs(jobs: Sequence[Job], execute: Execute, *, workers: int | None = None, ray: str | None = None,
             num_cpus: float = 1.0, num_gpus: float = 0.0) -> Iterator[Event]:
    """Every job's events: in a local pool of `workers` processes (default one per core) or, with
    `ray` ("auto" or a cluster address), as Ray tasks (joined here, and left afterwards if this
    call joined)."""
    if not jobs:
        return
    disconnect = ray is not None and connect_ray(ray)
    try:
        if ray is not None:
            yield from run_ray(jobs, execute, num_cpus, num_gpus)
        else:
            yield from run_pool(jobs, execute, min(workers or default_workers(), len(jobs)))
    finally:
        if disconnect:
            import ray as ray_module

            ray_module.shutdown()

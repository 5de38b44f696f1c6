"""`sweep`: many co-adaptation runs (families × methods × seeds) in a local pool or on Ray."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any, Sequence

import typer
from rich.live import Live
from rich.table import Table

from sgmorph.coadapt.scales import Scale
from sgmorph.config import PRECISIONS
from sgmorph_cli import errors
from sgmorph_cli import options
from sgmorph_cli import output
from sgmorph_cli.coadapt_cmd import RunsOption, runs_path

STATE_STYLES = {"queued": "dim", "running": "cyan", "finished": "green", "failed": "bold red"}


def parse_seeds(text: str) -> list[int]:
    """--seeds '0,1,2': comma-separated whole numbers ≥ 0 (else a usage error)."""
    try:
        seeds = [int(v) for v in options.parse_ids(text, "--seeds")]
    except ValueError:
        errors.usage_error(f"--seeds must be comma-separated whole numbers, got {text!r}")
    if min(seeds) < 0:
        errors.usage_error(f"--seeds must be at least 0, got {text!r}")
    return seeds


def runs_table(statuses: Sequence[Any], title: str, width: int = 80) -> Table:
    """One row per run: state, cycle (the one running, or designs built), episodes, best so far,
    note; fitted to `width` columns (output.fitted_table: --json has every note whole)."""
    rows: list[list[str | tuple[str, str]]] = []
    for s in statuses:
        note = s.error or ("finished before" if s.skipped else "")
        best = "–" if s.best is None else f"{s.best:.3f}"
        rows.append([s.run_id, (s.state, STATE_STYLES[s.state]), f"{s.cycle}/{s.cycles}", str(s.episodes), best, note])
    right = {name: "right" for name in ("cycle", "episodes", "best so far")}
    return output.fitted_table(["run", "state", "cycle", "episodes", "best so far", "note"], rows, width, title, right)


def finished_line(status: Any) -> str:
    """The line a sweep without a terminal prints when a run ends."""
    best = "–" if status.best is None else f"{status.best:.3f}"
    line = (f"{status.run_id}: {status.state}, {status.cycle}/{status.cycles} cycles, {status.episodes} episodes, "
            f"best so far {best}")
    return line + (f" ({status.error})" if status.error else "") + (" (finished before)" if status.skipped else "")


def register(app: typer.Typer) -> None:
    @app.command("sweep")
    @options.field_options(Scale, "scale_values", "--scale paper: {}.")
    def sweep_cmd(
        envs: str = typer.Option(..., "--env", "--envs", help="Family, or comma-separated families (halfcheetah,crawler)."),
        methods: str = typer.Option(..., "--methods", help="Comma-separated: sgmorph, random, predictor, gnn-only, no-transfer."),
        seeds: str = typer.Option("0", "--seeds", help="Comma-separated run seeds (0,1,2)."),
        scale: str = typer.Option("small", "--scale", help="paper | small | tiny (every value below overrides it), for every run."),
        scale_values: dict[str, Any] | None = None,  # one option per count of Scale, as coadapt's
        settings: list[str] = options.SetOption,
        precision: str = typer.Option("auto", "--precision", help="auto, float32 or bfloat16, for every run (as coadapt's)."),
        threads: int = typer.Option(1, "--threads", min=0, help="torch threads of each run (0: all cores)."),
        device: str = typer.Option("auto", "--device", help="Where each run's networks compute: auto, cpu, cuda or cuda:N, resolved where the run runs (on Ray: that node's GPU; give --num-gpus)."),
        workers: int | None = typer.Option(None, "--workers", min=1, help="Runs at a time in the local pool (default: one per core)."),
        ray: str | None = typer.Option(None, "--ray", help="Run on Ray: auto (start or join a local instance) or a cluster address."),
        num_cpus: float | None = typer.Option(None, "--num-cpus", parser=options.at_least_zero, help="CPUs per run as a Ray task (default 1; with --ray)."),
        num_gpus: float | None = typer.Option(None, "--num-gpus", parser=options.at_least_zero, help="GPUs per run as a Ray task (default 0; with --ray)."),
        runs: Path = RunsOption,
        store: Path = typer.Option(None, "--store", help="The store a family given by name was collected into, as coadapt's --store (default: $SGMORPH_STORE or ./sgmorph-store)."),
        into: Path = typer.Option(None, "--into", help="When the runs finish, merge every finished run's store into this store (as `store merge`), so that their experience trains one generalist."),
        json_out: bool = options.JsonOption,
    ) -> None:
        """Co-adapt every family × method × seed as separate runs; run again with the same command to resume."""
        from sgmorph.coadapt.plan import METHODS
        from sgmorph.coadapt.scales import SCALES
        from sgmorph.coadapt.sweep import merge_runs, summary_results, sweep, sweep_specs
        from sgmorph.report.summary import summary_markdown
        from sgmorph.store import Store

        method_list = options.parse_ids(methods, "--methods")
        for method in method_list:
            options.check_choice(method, METHODS, "--methods")
        options.check_choice(scale, tuple(SCALES), "--scale")
        options.check_choice(precision, PRECISIONS, "--precision")
        if ray is None and (num_cpus is not None or num_gpus is not None):
            errors.usage_error("--num-cpus and --num-gpus are the resources of a Ray task: they need --ray")
        if ray is not None and workers is not None:
            errors.usage_error("--workers sizes the local pool; with --ray, Ray places the runs (see --num-cpus)")
        seed_list, env_list = parse_seeds(seeds), options.parse_ids(envs, "--env")
        chosen = options.make_scale(scale, settings, scale_values)
        from sgmorph.nn.device import DeviceError, resolve_device

        try:
            resolve_device(device)
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="--device") from None
        except DeviceError as exc:  # the pool's runs compute here; on Ray, on their nodes
            if ray is None:
                errors.fail(str(exc))
        folder = runs_path(runs)
        into_root = options.store_path(into, write=True) if into is not None else None

        def work() -> list[Any]:
            specs = sweep_specs(env_list, method_list, seed_list, scale, chosen, precision, Store(options.store_path(store)))
            where = f"Ray ({ray})" if ray is not None else "local pool"
            live = Live(console=output.err_console, transient=True, auto_refresh=False)
            ended: set[str] = set()

            def show(statuses: list[Any]) -> None:
                live.update(runs_table(statuses, f"sweep of {len(statuses)} runs, {where}", output.err_console.width),
                            refresh=True)

            def lines(statuses: list[Any]) -> None:  # no terminal (a log file, CI): one line per run that ends
                for s in statuses:
                    if s.state in ("finished", "failed") and s.run_id not in ended:
                        ended.add(s.run_id)
                        output.err_console.print(finished_line(s), highlight=False, soft_wrap=True, markup=False)

            tty = output.err_console.is_terminal
            with contextlib.nullcontext() if json_out or not tty else live:  # --json: no table on stderr either
                return sweep(folder, specs, workers=workers, ray=ray, num_cpus=1.0 if num_cpus is None else num_cpus,
                             num_gpus=0.0 if num_gpus is None else num_gpus, threads=threads, device=device,
                             on_change=None if json_out else show if tty else lines)

        statuses = errors.run(work)
        merged = None
        if into_root is not None:
            merged = errors.run(lambda: merge_runs(folder, statuses, Store(into_root)))
        if json_out:
            output.print_json([s.row() for s in statuses] if merged is None else
                              {"runs": [s.row() for s in statuses], "merged": merged.as_dict()})
        else:
            output.console.print(runs_table(statuses, f"sweep under {folder}", output.console.width))
            if merged is not None:
                output.console.print(
                    f"merged {len(merged.sources)} finished runs into {into_root}: {merged.batches} batches "
                    f"({merged.episodes} episodes), {merged.models} models copied; {merged.skipped_batches} "
                    "batches it held already", highlight=False, soft_wrap=True)
            results = errors.run(lambda: summary_results(folder, statuses))
            if results:
                output.console.print(summary_markdown(results), markup=False, highlight=False, soft_wrap=True)
        if any(s.state == "failed" for s in statuses):
            raise typer.Exit(1)

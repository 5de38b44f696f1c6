"""`verify`: train proposed designs and controls of the same graphs (uniform random, near the
stored designs, the best stored one) from scratch, under one budget, and say how often the
advice won (docs/advisor.md, "verify")."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich import box
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from sgmorph.design.request import CONTROL_ARMS, Budget, VerifyRequest
from sgmorph_cli import errors, options, output
from sgmorph_cli.sweep_cmd import parse_seeds

_REQUEST = VerifyRequest()
_BUDGET = _REQUEST.budget


def _fmt(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _interval(pair: list[float | None]) -> str:
    low, high = pair
    return "–" if low is None or high is None else f"[{low:.2f}, {high:.2f}]"


def print_result(result: dict[str, Any], plot: Path | None) -> None:
    """The verdict: one row per arm of controls (wins, win rate, test, median difference, means and
    ratio, all by proposal), then the rank agreement of score and achieved."""
    table = Table(title=f"verify {result['verify_id']}: proposals against controls of their graphs, by proposal",
                  title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
    for name in ("controls", "pairs", "wins", "win rate [95 %]", "p", "median diff. [95 %]", "ratio"):
        table.add_column(name, justify="left" if name == "controls" else "right", no_wrap=True)
    for source, arm in result["arms"].items():
        table.add_row(source, str(arm["pairs"]), f"{arm['wins']:g}",
                      f"{_fmt(arm['win_rate'], 2)} {_interval(arm['win_rate_interval'])}", _fmt(arm["p_value"], 4),
                      f"{_fmt(arm['median_difference'], 2)} {_interval(arm['median_difference_interval'])}",
                      _fmt(arm["ratio"], 2))
    output.console.print(table)
    rank = result["rank"]
    output.console.print(
        f"rank agreement of score and achieved within graphs ({rank['graphs']} graphs of 3+ designs, "
        f"{rank['graphs_skipped']} skipped, {rank['designs']} designs, weights {rank['weighting']}): "
        f"Kendall τ-b {_fmt(rank['kendall_tau_b'], 2)} {_interval(rank['kendall_tau_b_interval'])}, "
        f"Spearman ρ {_fmt(rank['spearman'], 2)} {_interval(rank['spearman_interval'])}; "
        f"Spearman ρ over all designs {_fmt(result['spearman'], 2)} {_interval(result['spearman_interval'])}",
        highlight=False, soft_wrap=True)
    b = result["budget"]
    output.console.print(
        f"a pair is (proposal, control, seed), a tie counting half; intervals and p (one-sided Wilcoxon of each "
        f"proposal's mean difference) are by proposal; ratio: mean achieved of proposals / of controls; "
        f"achieved = evaluation return: mean of "
        f"{b['eval_episodes']} deterministic episodes of {b['max_steps']} steps, "
        f"after {b['episodes']} training episodes with {b['updates']} SAC updates each, from scratch"
        + (f"; plot: {plot}" if plot is not None else ""), highlight=False, soft_wrap=True)
    for best in result["best_stored"]:
        by = "evaluation return" if best["ranked_by"] == "evaluation_return" else "best training return"
        output.console.print(f"best-stored control of {best['morphology']}: {best['design_id']}, ranked by {by} "
                             f"({best['value']:.3f})", highlight=False, soft_wrap=True)
    kept = result.get("kept")
    if kept is not None:
        output.console.print(f"kept: {kept['batches']} batches, {kept['episodes']} episodes, {kept['steps']} steps "
                             "of these trainings added to the store", highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    @app.command("verify")
    def verify_cmd(
        proposals: str | None = typer.Option(None, "--proposals", help="Proposal set id (default: the latest `propose` recorded)."),
        env: str | None = typer.Option(None, "--env", help="Family (needed with --design)."),
        morphology: str | None = typer.Option(None, "--morphology", help="Graph of the --design values."),
        designs: list[str] = typer.Option([], "--design", help="Design values v1,v2,... to check instead of a proposal set (repeatable)."),
        controls: int = typer.Option(_REQUEST.controls, "--controls", min=1, help="Random designs of the same graph per proposal, per random arm (uniform, near-data)."),
        controls_from: list[str] = typer.Option(list(_REQUEST.controls_from), "--controls-from", help=f"Control arms, repeatable or comma-separated: {', '.join(CONTROL_ARMS)}."),
        control_seed: int = typer.Option(_REQUEST.control_seed, "--control-seed", min=0, help="Seed of the controls' draw (recorded)."),
        seeds: str = typer.Option(",".join(map(str, _REQUEST.seeds)), "--seeds", help="Training seeds, comma-separated: every design is trained once per seed."),
        episodes: int = typer.Option(_BUDGET.episodes, "--episodes", min=1, help="Training episodes per design."),
        updates: int = typer.Option(_BUDGET.updates, "--updates", min=1, help="SAC updates after each training episode."),
        max_steps: int = typer.Option(_BUDGET.max_steps, "--max-steps", min=1, help="Steps per episode (training and evaluation)."),
        eval_episodes: int = typer.Option(_BUDGET.eval_episodes, "--eval-episodes", min=1, help="Deterministic evaluation episodes per trained design."),
        plot: Path | None = typer.Option(None, "--plot", "-o", help="PNG of score against achieved (default: <store>/verify/<id>.png)."),
        workers: int | None = typer.Option(None, "--workers", min=1, help="Trainings at a time in the local pool (default: one per core)."),
        ray: str | None = typer.Option(None, "--ray", help="Run the trainings on Ray: auto or a cluster address."),
        threads: int = typer.Option(1, "--threads", min=0, help="torch threads of each training."),
        overrides: list[str] | None = options.SetOption,
        keep: bool = typer.Option(False, "--keep", help="Add the trainings' episodes (training and evaluation) to the store afterwards."),
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Check advice before building: train each proposal and random controls from scratch, compare."""
        from sgmorph.design.controls import ControlError, parse_arms
        from sgmorph.design.verify import prepare, run_verify, sac_settings
        from sgmorph.report.verify_plot import plot_verify
        from sgmorph.store import Store

        if plot is not None:
            from sgmorph.outputs import png_path

            plot = errors.run(lambda: png_path(plot))
        parsed = []
        for text in designs:
            value = options.parse_design(text)
            if isinstance(value, str):
                errors.usage_error("--design random is what the controls are; give the values to check")
            parsed.append(value)
        seed_list = parse_seeds(seeds)
        try:
            arms = parse_arms(controls_from)
        except ControlError as exc:
            errors.usage_error(str(exc))
        root = options.store_path(store)
        s = errors.run(lambda: Store(root, must_exist=True))
        request = VerifyRequest(env, proposals, morphology, parsed, controls, seed_list, control_seed,
                                errors.run(lambda: Budget(episodes, updates, max_steps, eval_episodes)),
                                arms,
                                errors.run(lambda: sac_settings(overrides or [])))
        plan = errors.run(lambda: prepare(s, request))
        columns = (TextColumn("trainings"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        with output.progress(*columns, hidden=json_out) as bar:
            task = bar.add_task("verify", total=len(plan.jobs()))

            def show(event: dict[str, Any], done: int, total: int) -> None:
                bar.update(task, completed=done)

            result = errors.run(lambda: run_verify(plan, workers=workers, ray=ray, threads=threads, keep=keep,
                                                  on_event=show))
        out = errors.run(lambda: plot_verify(result, plot or root / "verify" / f"{result['verify_id']}.png"))
        result["plot"] = str(out)
        if json_out:
            output.print_json(result)
        else:
            print_result(result, out)

"""Commands of the design advisor: `propose` ranks the candidate robots, `score` scores given
designs, `landscape` maps a graph's design space (docs/advisor.md)."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any, Callable, Iterator

import typer
from rich import box
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from sgmorph.config import (
    DEFAULT_MIN_EPISODES,
    DEFAULT_OBJECTIVE_STATES,
    DEFAULT_PARTICLES,
    DEFAULT_PSO_ITERS,
    DEFAULT_START_STATES,
    LANDSCAPE_PSO_ITERS,
    OBJECTIVE_STATES,
    PRECISIONS,
)
from sgmorph_cli import errors
from sgmorph_cli import options
from sgmorph_cli import output

StatesOption = typer.Option(DEFAULT_OBJECTIVE_STATES, "--states",
                            help="What the objective averages over: start (step-0 states), trajectory "
                                 "(states along stored episodes) or both.")


@contextlib.contextmanager
def pso_progress(hidden: bool) -> Iterator[Callable[[str, int, int], None]]:
    """A rich progress bar per graph, fed by the advisor's progress(morphology, done, total)."""
    columns = (TextColumn("PSO {task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with output.progress(*columns, hidden=hidden) as bar:
        tasks: dict[str, Any] = {}

        def show(morphology: str, done: int, total: int) -> None:
            if morphology not in tasks:
                tasks[morphology] = bar.add_task(morphology, total=total)
            bar.update(tasks[morphology], completed=done)

        yield show


def print_designs(rows: list[dict[str, Any]], title: str, caption: str | None) -> None:
    """Designs as a table: rank, graph, DoF, design by parameter name, score, twin gap, data support."""
    # light borders and two-line headers keep the columns within an 80-column terminal
    table = Table(title=title, title_justify="left", caption=caption, caption_justify="left",
                  box=box.SIMPLE_HEAD, pad_edge=False, collapse_padding=True)
    width = max((len(f"{name}=0.000") for r in rows for name in r["params"]), default=6)
    for col in ("rank", "graph", "DoF", "design", "score", "twin\ngap", "stored\nepisodes", "nearest\nstored"):
        table.add_column(col, justify="left" if col in ("graph", "design") else "right", overflow="fold",
                         min_width=width if col == "design" else None)
    for r in rows:
        nearest = r["nearest_stored"]
        table.add_row(
            f"{r['rank']}{'*' if r.get('selected') else ''}{'≈' if r.get('within_twin_gap') else ''}",
            escape(r["morphology"]),
            str(r["dof"]),
            escape("\n".join(f"{name}={value:.3f}" for name, value in r["params"].items())),
            f"{r['score']:.4g}",
            f"{r['uncertainty']:.3g}",
            str(r["experience"]["episodes"]),
            "-" if nearest is None else f"{nearest['distance']:.2f}",
        )
    output.console.print(table)


def calibration_line(calibration: dict[str, Any]) -> str:
    """The footer of propose: how well o(ξ, G) orders the stored designs by their performance."""
    def rho(value: float | None) -> str:
        return "n/a" if value is None else f"{value:+.2f}"

    return (f"calibration: Spearman ρ(score, best return) {rho(calibration['spearman'])} overall, "
            f"{rho(calibration['spearman_within_graph'])} within graphs; {calibration['note']}")


def register(app: typer.Typer) -> None:
    @app.command("propose")
    def propose(
        env: str = typer.Option(None, "--env", help="Family (default: that of the latest generalist)."),
        top: int = typer.Option(3, "--top", min=1, help="Show and record the best K candidates."),
        json_out: bool = options.JsonOption,
        select: str = typer.Option("greedy", "--select", help="greedy, or rank: p(r) ∝ log(k+2) − log(r)."),
        fix: list[str] = typer.Option([], "--fix", help="Pin a design parameter, NAME=VALUE (repeatable)."),
        graphs: str = typer.Option(None, "--graphs", help="Candidate graphs ID,ID,... (default: all with data)."),
        model: str = typer.Option(None, "--model", help="Generalist model id (default: latest for the family)."),
        particles: int = typer.Option(DEFAULT_PARTICLES, "--particles", min=1, help="PSO particles per graph."),
        pso_iters: int = typer.Option(DEFAULT_PSO_ITERS, "--pso-iters", min=1, help="PSO iterations per graph."),
        start_states: int = typer.Option(DEFAULT_START_STATES, "--start-states", min=1, help="States per graph in the objective."),
        states: str = StatesOption,
        min_episodes: int = typer.Option(DEFAULT_MIN_EPISODES, "--min-episodes", min=1,
                                         help="Episodes a stored design needs to count in the calibration."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of PSO, state subset and selection."),
        precision: str = typer.Option(None, "--precision", help="Objective precision in the search: auto, "
                                      "float32 or bfloat16 (auto, the default: bfloat16 where the CPU or GPU has it natively)."),
        threads: int = options.ThreadsOption,
        device: str = options.DeviceOption,
        store: Path = options.StoreOption,
    ) -> None:
        """Which robot to build next: PSO of the generalist's objective per graph, ranked."""
        from sgmorph.design.advisor import parse_fixes
        from sgmorph.design.advisor import propose as run_propose
        from sgmorph.errors import AdvisorError
        from sgmorph.store import Store

        options.check_choice(select, ("greedy", "rank"), "--select")
        options.check_choice(precision, PRECISIONS, "--precision")
        options.check_choice(states, OBJECTIVE_STATES, "--states")
        options.set_threads(threads)
        chosen_device = options.use_device(device)

        try:
            fixes = parse_fixes(fix)  # a malformed pin is a usage error, before the store is looked at
        except AdvisorError as exc:
            errors.usage_error(str(exc))
        graph_ids = options.parse_ids(graphs, "--graphs") if graphs else None

        def action() -> Any:
            with pso_progress(hidden=json_out) as show:
                return run_propose(
                    Store(options.store_path(store), must_exist=True),
                    env,
                    top=top,
                    select=select,  # type: ignore[arg-type]
                    fixes=fixes,
                    graphs=graph_ids,
                    model_id=model,
                    particles=particles,
                    pso_iters=pso_iters,
                    start_states=start_states,
                    seed=seed,
                    precision=precision,
                    progress=show,
                    states=states,
                    min_episodes=min_episodes,
                    device=chosen_device,
                )

        proposal = errors.run(action)
        output.print_device(chosen_device)
        calibration = proposal.calibration.to_json()
        rows = [{**r, "calibration": calibration} for r in proposal.rows(top)]
        shortfall = proposal.shortfall(top, graph_ids is not None)
        if json_out:
            output.print_json(rows)
            if shortfall:
                output.err_console.print(f"note: {shortfall}", highlight=False, soft_wrap=True)
            return
        ties = any(r["within_twin_gap"] for r in rows)
        print_designs(rows, f"{proposal.family}: candidates ranked by o(ξ, G) (model {proposal.model_id})",
                      "* selected to build next" + ("; ≈ score within the twin gap of the next rank's: "
                                                    "their order is not resolved" if ties else ""))
        if shortfall:
            output.console.print(shortfall, highlight=False)
        output.console.print(calibration_line(calibration), highlight=False)
        output.console.print(f"recorded as proposal set {proposal.proposal_set}", highlight=False)

    @app.command("score")
    def score(
        env: str = typer.Option(..., "--env", help="Family."),
        morphology: str = typer.Option(..., "--morphology", help="Morphology id (graph) of the designs."),
        design: list[str] = typer.Option(..., "--design", help="A design v1,v2,... (repeatable)."),
        model: str = typer.Option(None, "--model", help="Generalist model id (default: latest for the family)."),
        start_states: int = typer.Option(DEFAULT_START_STATES, "--start-states", min=1, help="States in the objective."),
        states: str = StatesOption,
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the state subset."),
        threads: int = options.ThreadsOption,
        device: str = options.DeviceOption,
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Score given designs with the generalist's objective, as propose would, without a search."""
        from sgmorph.design.advisor import score_designs
        from sgmorph.store import Store

        options.check_choice(states, OBJECTIVE_STATES, "--states")
        options.set_threads(threads)
        designs = []
        for text in design:
            parsed = options.parse_design(text)
            if parsed == "random":
                errors.usage_error("score --design wants the values of a design, not 'random'")
            designs.append(parsed)
        chosen_device = options.use_device(device)

        rows = errors.run(lambda: score_designs(Store(options.store_path(store), must_exist=True), env, morphology,
                                                designs, model, start_states, seed, states, chosen_device))
        output.print_device(chosen_device)
        if json_out:
            output.print_json(rows)
            return
        order = sorted(range(len(rows)), key=lambda k: -rows[k]["score"])
        shown = [{**rows[k], "rank": rank, "experience": rows[k]["support"], "nearest_stored": rows[k]["support"]["nearest"]}
                 for rank, k in enumerate(order, start=1)]
        print_designs(shown, f"{env}/{morphology}: o(ξ, G) of the given designs (model {rows[0]['model']})", None)

    @app.command("landscape")
    def landscape(
        env: str = typer.Option(..., "--env", help="Family."),
        morphology: str = typer.Option(..., "--morphology", help="Morphology id (graph) to map."),
        out: Path = typer.Option(Path("landscape.png"), "-o", "--out", help="PNG file to write."),
        model: str = typer.Option(None, "--model", help="Generalist model id (default: latest for the family)."),
        particles: int = typer.Option(DEFAULT_PARTICLES, "--particles", min=1, help="PSO particles (their designs are mapped too)."),
        pso_iters: int = typer.Option(LANDSCAPE_PSO_ITERS, "--pso-iters", min=1, help="PSO iterations."),
        start_states: int = typer.Option(DEFAULT_START_STATES, "--start-states", min=1, help="States in the objective."),
        states: str = StatesOption,
        resolution: int = typer.Option(60, "--resolution", min=2, help="Grid points per axis of the map."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of PSO and start-state subset."),
        precision: str = typer.Option(None, "--precision", help="Objective precision of the map: auto, "
                                      "float32 or bfloat16 (auto, the default: bfloat16 where the CPU or GPU has it natively)."),
        threads: int = options.ThreadsOption,
        device: str = options.DeviceOption,
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Map the predicted performance over a graph's design space (PNG): its two parameters as
        axes, or with more parameters a 2-D PCA plane with the loadings beside it."""
        from sgmorph.design.advisor import map_design_space
        from sgmorph.store import Store

        options.check_choice(precision, PRECISIONS, "--precision")
        options.check_choice(states, OBJECTIVE_STATES, "--states")
        options.set_threads(threads)
        chosen_device = options.use_device(device)

        def action() -> Any:
            with pso_progress(hidden=json_out) as show:
                return map_design_space(
                    Store(options.store_path(store), must_exist=True), env, morphology, out, model, particles, pso_iters,
                    start_states, resolution, seed, precision, progress=show, states=states, device=chosen_device,
                )

        path, land = errors.run(action)
        output.print_device(chosen_device)
        if json_out:
            output.print_json({"path": str(path), "family": env, "morphology": morphology, "axes": land.axes_json()})
        else:
            output.console.print(f"wrote {path}", highlight=False)
            for axis, label in zip("xy", land.labels):
                output.console.print(f"{axis} axis: {label}", highlight=False, soft_wrap=True)


__all__ = ["register"]

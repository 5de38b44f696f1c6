"""Commands of the design advisor: `propose` ranks the candidate robots, `score` scores given
designs, `landscape` maps a graph's design space (docs/advisor.md)."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import typer
from rich import box
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from sgmorph.config import (
    ADVISORS, DEFAULT_ADVISOR, DEFAULT_BOUNDARY, DEFAULT_GAP_PENALTY, DEFAULT_MIN_EVALUATIONS, DEFAULT_OBJECTIVE_STATES,
    DEFAULT_PARTICLES, DEFAULT_PSO_ITERS, DEFAULT_START_STATES, DEFAULT_TRAINING_LABELS, DEFAULT_TRUST_RADIUS,
    DEFAULT_TWIN, LANDSCAPE_PSO_ITERS, OBJECTIVE_STATES, PRECISIONS, PSO_BOUNDARIES, TWIN_REDUCTIONS,
)
from sgmorph.design.trust import FAR_FROM_DATA
from sgmorph_cli import errors, options, output

@dataclass(frozen=True)
class ScoringOptions:
    """How a design is scored: the options of propose, score and landscape (the fields of
    SearchSettings of the same names)."""

    start_states: int = options.option_field(DEFAULT_START_STATES, "--start-states", min=1,
                                             help="States per graph in the objective.")
    states: str = options.option_field(DEFAULT_OBJECTIVE_STATES, "--states",
                                       help="What the objective averages over: start (step-0 states, the paper's), "
                                            "trajectory (states along stored episodes) or both.")
    twin: str = options.option_field(DEFAULT_TWIN, "--twin", help="How the score combines the two Q heads: min or mean.")
    gap_penalty: float = options.option_field(DEFAULT_GAP_PENALTY, "--gap-penalty", parser=options.at_least_zero,
                                              help="Conservatism: the score subtracts this many twin gaps.")


@dataclass(frozen=True)
class SwarmOptions:
    """How the designs are searched: the options of propose and landscape (SearchSettings'
    fields of the same names; --pso-iters differs in default, so each command has its own)."""

    particles: int = options.option_field(DEFAULT_PARTICLES, "--particles", min=1, help="PSO particles per graph.")
    trust_radius: float = options.option_field(DEFAULT_TRUST_RADIUS, "--trust-radius", parser=options.at_least_zero,
                                               help="Search within this distance of a stored design (RMS, [-1, 1] "
                                                    "units; 0: anywhere).")
    boundary: str = options.option_field(DEFAULT_BOUNDARY, "--boundary",
                                         help="PSO at the bounds: reflective, periodic or nearest.")
    precision: str | None = options.option_field(None, "--precision",
                                                 help="Objective precision in the search: auto, float32 or bfloat16 "
                                                      "(auto, the default: bfloat16 where the CPU or GPU has it "
                                                      "natively).")


SeedOption = typer.Option(0, "--seed", min=0, help="Seed of PSO, the state subset and selection.")
ModelOption = typer.Option(None, "--model", help="Generalist model id (default: latest for the family).")


def search_settings(scoring: dict[str, Any], seed: int, swarm: dict[str, Any] | None = None,
                    pso_iters: int = DEFAULT_PSO_ITERS, min_episodes: int = DEFAULT_MIN_EVALUATIONS,
                    learned: dict[str, Any] | None = None) -> Any:
    """The SearchSettings of the options (a value outside a choice is a usage error)."""
    from sgmorph.design.settings import SearchSettings

    given = {**scoring, **(swarm or {}), **(learned or {})}
    options.check_choice(given.get("advisor"), ADVISORS, "--advisor")
    options.check_choice(given["states"], OBJECTIVE_STATES, "--states")
    options.check_choice(given["twin"], TWIN_REDUCTIONS, "--twin")
    options.check_choice(given.get("boundary"), PSO_BOUNDARIES, "--boundary")
    options.check_choice(given.get("precision"), PRECISIONS, "--precision")
    return errors.run(lambda: SearchSettings(**given, pso_iters=pso_iters, seed=seed, min_episodes=min_episodes))


def print_warnings(lines: list[str]) -> None:
    """The generalist's warnings (interrupted, far from converged) on stderr."""
    for line in lines:
        output.err_console.print(f"[bold yellow]warning:[/] {escape(line)}", highlight=False, soft_wrap=True)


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
            "-" if nearest is None else f"{nearest['distance']:.2f}{'!' if r.get('far_from_data') else ''}",
        )
    output.console.print(table)


def print_proposal(proposal: Any, rows: list[dict[str, Any]], title: str, shortfall: str | None = None) -> None:
    """A proposal as propose and quickstart show it: the table and what its marks mean, a
    shortfall of candidates, the calibration and the proposal set it was recorded as."""
    captions = ["* selected to build next"]
    if any(r["within_twin_gap"] for r in rows):
        captions.append("≈ score within the twin gap of the next rank's: their order is not resolved")
    if any(r["far_from_data"] for r in rows):
        captions.append(FAR_CAPTION.format(far=FAR_FROM_DATA))
    print_designs(rows, title, "\n".join(captions))
    if shortfall:
        output.console.print(shortfall, highlight=False)
    if proposal.advice is not None:
        output.console.print(advice_line(proposal.advice.to_json()), highlight=False, soft_wrap=True)
    if proposal.calibration is not None:
        output.console.print(calibration_line(proposal.calibration.to_json()), highlight=False, soft_wrap=True)
    output.console.print(f"recorded as proposal set {proposal.proposal_set} "
                         f"(`sgmorph verify --proposals {proposal.proposal_set}` checks it)", highlight=False)


def advice_line(advice: dict[str, Any]) -> str:
    """Which advisor ranked, the designs and labels each graph had, and the note when that is too little."""
    graphs = ", ".join(f"{g['morphology']} {g['designs']}/{g['labels']}" for g in advice["graphs"])
    chosen = advice["used"] if advice["requested"] == advice["used"] else f"{advice['used']} (auto)"
    line = f"advisor {chosen}; stored designs/labels per graph: {graphs}"
    bench = advice.get("measured")
    if bench is not None:
        low, high = bench["kendall_tau_b_interval"]
        data = "stored designs" if advice["used"] == "q" else "labels"
        line += (f"\nmeasured with {bench['per_graph']} {data} per graph on the labelled-design benchmark: it ranked "
                 f"held-out designs of a graph at Kendall τ-b {bench['kendall_tau_b']:+.2f} [{low:+.2f}, {high:+.2f}]")
        won = bench.get("rounds")
        if won is not None:
            lo, hi = won["near_data_win_rate_interval"]
            line += (f"; in its rounds on the {won['stores']} stores, proposals from {won['per_graph']} per graph "
                     "beat near-data designs in "
                     f"{won['near_data_win_rate']:.0%} [{lo:.0%}, {hi:.0%}] of {won['pairs']} pairs")
        line += f" ({bench['where']})"
    return line if advice["note"] is None else f"{line}\n{advice['note']}"


def calibration_line(calibration: dict[str, Any]) -> str:
    """The footer of propose: how well the score orders the evaluated stored designs (in-sample),
    with its intervals and verdict, and the latest verify result of the generalist."""
    def rho(value: float | None, interval: list[float | None]) -> str:
        if value is None:
            return "n/a"
        low, high = interval
        return f"{value:+.2f}" + ("" if low is None or high is None else f" [{low:+.2f}, {high:+.2f}]")

    rank = calibration["rank"]
    line = (f"calibration (in-sample): Spearman ρ(score, evaluation return) "
            f"{rho(calibration['spearman'], calibration['spearman_interval'])} overall; within graphs Kendall τ-b "
            f"{rho(rank['kendall_tau_b'], rank['kendall_tau_b_interval'])}, Spearman ρ "
            f"{rho(rank['spearman'], rank['spearman_interval'])} (95 % bootstrap); {calibration['note']}")
    verified = calibration.get("verify")
    if verified is None:
        return line + ("\nnot verified: no `sgmorph verify` of proposals of this generalist and search settings "
                       "(it trains the proposals and controls of their graphs to check)")
    arms = verified.get("arms") or {"uniform": verified}  # a check recorded before arms: its one arm
    won = []
    for source, arm in arms.items():
        low, high = arm["win_rate_interval"]
        ci = "" if low is None or high is None else f", 95 % CI {low:.0%}–{high:.0%}"
        ratio = "" if arm.get("ratio") is None else f", ratio {arm['ratio']:.2f}"
        won.append(f"{arm['wins']:g} of {arm['pairs']} pairs against {source} controls ({arm['win_rate']:.0%}{ci}{ratio})")
    return line + (f"\nverified ({verified['verify_id']}, proposal set {verified.get('proposal_set')}, same search): "
                   "proposals won " + "; ".join(won))


FAR_CAPTION = ("! nearest stored design farther than {far} (RMS over parameters in [-1, 1] units, a quarter of each "
               "range): an extrapolation of the generalist")


def register(app: typer.Typer) -> None:
    @app.command("propose")
    @options.field_options(ScoringOptions, "scoring")
    @options.field_options(SwarmOptions, "swarm")
    def propose(
        env: str = typer.Option(None, "--env", help="Family (default: that of the latest generalist)."),
        top: int = typer.Option(3, "--top", min=1, help="Show and record the best K candidates."),
        json_out: bool = options.JsonOption,
        select: str = typer.Option("greedy", "--select", help="greedy, or rank: p(r) ∝ log(k+2) − log(r)."),
        fix: list[str] = typer.Option([], "--fix", help="Pin a design parameter, NAME=VALUE (repeatable)."),
        graphs: str = typer.Option(None, "--graphs", help="Candidate graphs ID,ID,... (default: all with data)."),
        model: str = ModelOption,
        pso_iters: int = typer.Option(DEFAULT_PSO_ITERS, "--pso-iters", min=1, help="PSO iterations per graph."),
        scoring: dict[str, Any] | None = None,  # the options of ScoringOptions
        swarm: dict[str, Any] | None = None,  # the options of SwarmOptions
        min_episodes: int = typer.Option(DEFAULT_MIN_EVALUATIONS, "--min-episodes", min=1,
                                         help="Evaluation episodes a stored design needs to count in the calibration."),
        advisor: str = typer.Option(DEFAULT_ADVISOR, "--advisor",
                                    help="Who ranks: q (the generalist's score), gp (a GP on the evaluated designs), "
                                         "hybrid (the GP with the score as prior mean) or auto (by labels per graph)."),
        training_labels: bool = typer.Option(DEFAULT_TRAINING_LABELS, "--training-labels/--no-training-labels",
                                             help="gp, hybrid, auto: label designs without evaluation episodes by "
                                                  "their best training return."),
        seed: int = SeedOption,
        threads: int = options.ThreadsOption,
        device: str = options.DeviceOption,
        store: Path = options.StoreOption,
    ) -> None:
        """Which robot to build next: PSO of the generalist's objective per graph (or a GP on the
        evaluated designs: --advisor), ranked."""
        from sgmorph.design.advisor import parse_fixes
        from sgmorph.design.advisor import propose as run_propose
        from sgmorph.errors import AdvisorError
        from sgmorph.store import Store

        options.check_choice(select, ("greedy", "rank"), "--select")
        settings = search_settings(scoring or {}, seed, swarm, pso_iters, min_episodes,
                                   {"advisor": advisor, "training_labels": training_labels})
        options.set_threads(threads)
        chosen_device = options.use_device(device)

        try:
            fixes = parse_fixes(fix)  # a malformed pin is a usage error, before the store is looked at
        except AdvisorError as exc:
            errors.usage_error(str(exc))
        graph_ids = options.parse_ids(graphs, "--graphs") if graphs else None

        def action() -> Any:
            with pso_progress(hidden=json_out) as show:
                return run_propose(Store(options.store_path(store), must_exist=True), env, top=top,
                                   select=select, fixes=fixes, graphs=graph_ids, model_id=model,  # type: ignore[arg-type]
                                   settings=settings, progress=show, device=chosen_device)

        proposal = errors.run(action)
        output.print_device(chosen_device)
        print_warnings(proposal.generalist.warnings(proposal.family))
        calibration = proposal.calibration.to_json()
        advice = proposal.advice.to_json()
        rows = [{**r, "calibration": calibration, "advisor": advice, "generalist": proposal.generalist.to_json(),
                 "proposal_set": proposal.proposal_set} for r in proposal.rows(top)]
        shortfall = proposal.shortfall(top, graph_ids is not None)
        if json_out:
            output.print_json(rows)
            if shortfall:
                output.err_console.print(f"note: {shortfall}", highlight=False, soft_wrap=True)
            return
        print_proposal(proposal, rows,
                       f"{proposal.family}: candidates ranked by the advisor's score (model {proposal.model_id})", shortfall)

    @app.command("score")
    @options.field_options(ScoringOptions, "scoring")
    def score(
        env: str = typer.Option(..., "--env", help="Family."),
        morphology: str = typer.Option(..., "--morphology", help="Morphology id (graph) of the designs."),
        design: list[str] = typer.Option(..., "--design", help="A design v1,v2,... (repeatable)."),
        model: str = ModelOption,
        scoring: dict[str, Any] | None = None,  # the options of ScoringOptions
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the state subset."),
        threads: int = options.ThreadsOption,
        device: str = options.DeviceOption,
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Score given designs with the generalist's objective, as propose would, without a search."""
        from sgmorph.design.advisor import score_designs
        from sgmorph.store import Store

        settings = search_settings(scoring or {}, seed)
        options.set_threads(threads)
        designs = []
        for text in design:
            parsed = options.parse_design(text)
            if parsed == "random":
                errors.usage_error("score --design wants the values of a design, not 'random'")
            designs.append(parsed)
        chosen_device = options.use_device(device)

        rows = errors.run(lambda: score_designs(Store(options.store_path(store), must_exist=True), env, morphology,
                                                designs, model, settings, chosen_device))
        output.print_device(chosen_device)
        print_warnings(_generalist_warnings(rows[0]["generalist"], env))
        if json_out:
            output.print_json(rows)
            return
        order = sorted(range(len(rows)), key=lambda k: -rows[k]["score"])
        shown = [{**rows[k], "rank": rank, "experience": rows[k]["support"], "nearest_stored": rows[k]["support"]["nearest"]}
                 for rank, k in enumerate(order, start=1)]
        captions = []
        if any(r["within_twin_gap"] for r in rows):
            captions.append("≈ score within the twin gap of another design's: the generalist does not resolve their order")
        if any(r["far_from_data"] for r in rows):
            captions.append(FAR_CAPTION.format(far=FAR_FROM_DATA))
        print_designs(shown, f"{env}/{morphology}: the advisor's score of the given designs (model {rows[0]['model']})",
                      "\n".join(captions) or None)

    @app.command("landscape")
    @options.field_options(ScoringOptions, "scoring")
    @options.field_options(SwarmOptions, "swarm")
    def landscape(
        env: str = typer.Option(..., "--env", help="Family."),
        morphology: str = typer.Option(..., "--morphology", help="Morphology id (graph) to map."),
        out: Path = typer.Option(Path("landscape.png"), "-o", "--out", help="PNG file to write."),
        model: str = ModelOption,
        pso_iters: int = typer.Option(LANDSCAPE_PSO_ITERS, "--pso-iters", min=1, help="PSO iterations."),
        scoring: dict[str, Any] | None = None,  # the options of ScoringOptions
        swarm: dict[str, Any] | None = None,  # the options of SwarmOptions
        resolution: int = typer.Option(60, "--resolution", min=2, help="Grid points per axis of the map."),
        seed: int = SeedOption,
        threads: int = options.ThreadsOption,
        device: str = options.DeviceOption,
        store: Path = options.StoreOption,
        json_out: bool = options.JsonOption,
    ) -> None:
        """Map the predicted performance over a graph's design space (PNG): its two parameters as
        axes, or with more parameters a 2-D PCA plane with the loadings beside it."""
        from sgmorph.design.advisor import map_design_space
        from sgmorph.store import Store

        settings = search_settings(scoring or {}, seed, swarm, pso_iters)
        options.set_threads(threads)
        chosen_device = options.use_device(device)

        def action() -> Any:
            with pso_progress(hidden=json_out) as show:
                return map_design_space(Store(options.store_path(store), must_exist=True), env, morphology, out, model,
                                        settings, resolution, progress=show, device=chosen_device)

        path, land = errors.run(action)
        output.print_device(chosen_device)
        if json_out:
            output.print_json({"path": str(path), "family": env, "morphology": morphology, "axes": land.axes_json(),
                               "within_twin_gap_above": land.tie_level})
        else:
            output.console.print(f"wrote {path}", highlight=False)
            for axis, label in zip("xy", land.labels):
                output.console.print(f"{axis} axis: {label}", highlight=False, soft_wrap=True)
            if land.tie_level is not None:
                output.console.print(f"dashed red line: scores above {land.tie_level:.4g} are within the twin gap "
                                     "of the best design's (not resolved)", highlight=False, soft_wrap=True)


def _generalist_warnings(info: dict[str, Any], family: str) -> list[str]:
    """GeneralistInfo.warnings of a generalist described as JSON (score's rows carry it)."""
    from sgmorph.design.records import GeneralistInfo
    from sgmorph.design.trust import Convergence

    c = info["convergence"]
    return GeneralistInfo(info["model_id"], info["interrupted"], Convergence(c["updates"], c["tau"], c["gamma"])).warnings(family)


__all__ = ["register"]

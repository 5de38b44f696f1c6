"""How far the advisor can be trusted on the store's own designs: does o(ξ, G) order the
stored designs the way their evaluation returns order them?

The calibration of `propose` is *in-sample*: Spearman's ρ between the score under the
current generalist and the evaluation return (sgmorph.measures) of every stored
design with at least `min_episodes` evaluation episodes, over all of them and within graphs
(the mean over graphs with at least MIN_DESIGNS_PER_GRAPH such designs; ordering graphs by
their number of joints alone can make the overall ρ look good), each with a bootstrap
interval, and a verdict. The generalist has seen these designs' experience, so the figure
is an upper bound on how well it ranks designs it has not seen; `sgmorph verify` measures
that.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from sgmorph.config import DEFAULT_MIN_EVALUATIONS
from sgmorph.measures import evaluation_return
from sgmorph.store.provenance import EVALUATION, PURPOSE_SQL
from sgmorph.design.stats import Interval, bootstrap_interval, rank_correlation, within_graph_correlation
from sgmorph.design.trust import MIN_DESIGNS, verdict
from sgmorph.morphology import Morphology
from sgmorph.store import Store
from sgmorph.store.catalog import sql_str

MIN_DESIGNS_PER_GRAPH = 3
"""A graph counts towards the within-graph ρ with at least this many designs."""


@dataclass(frozen=True)
class Calibration:
    """ρ between predicted score and evaluation return over stored designs (in-sample)."""

    spearman: float | None
    spearman_within_graph: float | None
    spearman_interval: Interval
    spearman_within_graph_interval: Interval
    designs: int
    graphs_within: int
    min_episodes: int
    rows: tuple[dict[str, Any], ...]
    """(morphology, design_id, episodes, score, achieved) of every design counted."""
    verified: dict[str, Any] | None = None
    """The latest `verify` of a proposal set of the same generalist and search settings, if any
    (out of sample; sgmorph.design.checks.latest_verify)."""

    @property
    def verdict(self) -> str:
        return verdict(self.spearman_within_graph, (self.spearman_within_graph_interval.low,
                                                    self.spearman_within_graph_interval.high), self.designs)

    @property
    def note(self) -> str:
        """A plain sentence on what the figures can be trusted for."""
        if self.designs == 0:
            return ("in-sample: no stored design has evaluation episodes (sgmorph verify measures the advice; "
                    "collect --policy specialist --deterministic --purpose evaluation measures a stored design)")
        if self.designs < MIN_DESIGNS:
            return (f"in-sample: only {self.designs} stored designs have evaluation episodes: too few designs to tell "
                    f"(need {MIN_DESIGNS})")
        if self.spearman_within_graph is None:
            return f"in-sample: no graph has {MIN_DESIGNS_PER_GRAPH}+ evaluated designs: too few designs to tell"
        return (f"in-sample over {self.designs} evaluated stored designs ({self.graphs_within} graphs with "
                f"{MIN_DESIGNS_PER_GRAPH}+): {self.verdict}")

    def verify_line(self) -> str | None:
        """The latest verify result in one line, if there is one."""
        v = self.verified
        if v is None:
            return None
        low, high = v["win_rate_interval"]
        ratio = "–" if v.get("ratio") is None else f"{v['ratio']:.2f}"
        rho = v.get("spearman_within_graph")
        arms = ", ".join(v.get("controls_from") or ["uniform"])
        return (f"verify {v['verify_id']}: proposals won {v['wins']} of {v['pairs']} pairs against controls of "
                f"their graphs ({arms}; {v['win_rate']:.0%}, 95 % CI {low:.0%}–{high:.0%}), ratio {ratio}, "
                f"ρ within graphs {'–' if rho is None else f'{rho:+.2f}'}")

    def to_json(self) -> dict[str, Any]:
        v = self.verified
        return {"in_sample": True, "spearman": self.spearman, "spearman_interval": self.spearman_interval.to_json(),
                "spearman_within_graph": self.spearman_within_graph,
                "spearman_within_graph_interval": self.spearman_within_graph_interval.to_json(),
                "designs": self.designs, "graphs_within": self.graphs_within, "min_episodes": self.min_episodes,
                "verdict": self.verdict, "note": self.note,
                "verify": None if v is None else {k: v.get(k) for k in (
                    "verify_id", "proposal_set", "controls_from", "pairs", "wins", "win_rate", "win_rate_interval",
                    "p_value", "ratio", "spearman_within_graph")}}


def rank_agreement(rows: Sequence[dict[str, Any]], min_episodes: int,
                   verified: dict[str, Any] | None = None) -> Calibration:
    """Calibration of rows with "morphology", "score" and "achieved"."""
    rows = tuple(rows)
    graphs = [r["morphology"] for r in rows]
    score = [r["score"] for r in rows]
    achieved = [r["achieved"] for r in rows]
    enough = len(rows) >= MIN_DESIGNS
    within_graphs = [g for g in sorted(set(graphs)) if graphs.count(g) >= MIN_DESIGNS_PER_GRAPH]

    def overall(_: np.ndarray, x: np.ndarray, y: np.ndarray) -> float | None:
        return rank_correlation(x, y)

    def within(g: np.ndarray, x: np.ndarray, y: np.ndarray) -> float | None:
        return within_graph_correlation(g, x, y, MIN_DESIGNS_PER_GRAPH)

    none = Interval(None, None)
    return Calibration(
        rank_correlation(score, achieved) if enough else None,
        within(np.asarray(graphs), np.asarray(score), np.asarray(achieved)) if rows else None,
        bootstrap_interval(graphs, score, achieved, overall) if enough else none,
        bootstrap_interval(graphs, score, achieved, within) if within_graphs else none,
        len(rows), len(within_graphs), min_episodes, rows, verified)


def stored_evaluations(store: Store, morphology: Morphology, min_episodes: int) -> list[dict[str, Any]]:
    """Every stored design of a graph with at least `min_episodes` evaluation episodes:
    design_id, design, episodes and achieved (its evaluation return)."""
    rows = store.query(
        'SELECT design_id, any_value(design) AS design, count(*) AS episodes, list("return") AS returns '
        f"FROM episodes WHERE family = {sql_str(morphology.family)} AND morphology = {sql_str(morphology.id)} "
        f"AND {PURPOSE_SQL} = {sql_str(EVALUATION)} GROUP BY design_id ORDER BY design_id"
    )
    return [{"morphology": morphology.id, "design_id": r["design_id"], "design": [float(v) for v in r["design"]],
             "episodes": int(r["episodes"]), "achieved": evaluation_return(r["returns"])}
            for r in rows if int(r["episodes"]) >= min_episodes]


def calibrate(
    store: Store,
    pool: Sequence[Morphology],
    score: Callable[[Morphology, np.ndarray], np.ndarray],
    min_episodes: int = DEFAULT_MIN_EVALUATIONS,
    verified: dict[str, Any] | None = None,
) -> Calibration:
    """In-sample calibration over the evaluated stored designs of the pool's graphs;
    score(morphology, designs [P, dim]) -> [P] is the objective the advisor ranks with."""
    rows = []
    for morphology in pool:
        stored = stored_evaluations(store, morphology, min_episodes)
        if not stored:
            continue
        scores = score(morphology, np.array([r["design"] for r in stored], dtype=np.float64))
        rows += [{**r, "score": float(s)} for r, s in zip(stored, scores)]
    return rank_agreement(rows, min_episodes, verified)

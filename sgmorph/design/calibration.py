"""How far the advisor can be trusted on the store's own designs: does o(ξ, G) order the
stored designs the way their evaluation returns order them?

The calibration of `propose` is *in-sample*: the rank agreement between the score under the
current generalist and the evaluation return (sgmorph.measures) of every stored design with
at least `min_episodes` evaluation episodes: Spearman's ρ over all of them, and within graphs
Kendall's τ-b and Spearman's ρ over all designs of each graph with at least
MIN_DESIGNS_PER_GRAPH such designs, pooled over graphs (sgmorph.design.stats; ordering graphs
by their number of joints alone can make the overall ρ look good), each with a bootstrap
interval, and a verdict on the within-graph τ-b. The generalist has seen these designs' experience, so the figure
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
from sgmorph.design.stats import (MIN_DESIGNS_PER_GRAPH, Interval, RankAgreement, overall_rank_correlation,
                                  within_graph_agreement)
from sgmorph.design.trust import MIN_DESIGNS, verdict
from sgmorph.morphology import Morphology
from sgmorph.store import Store
from sgmorph.store.catalog import sql_str

@dataclass(frozen=True)
class Calibration:
    """Rank agreement of predicted score and evaluation return over stored designs (in-sample)."""

    spearman: float | None
    spearman_interval: Interval
    within: RankAgreement
    designs: int
    min_episodes: int
    rows: tuple[dict[str, Any], ...]
    """(morphology, design_id, episodes, score, achieved) of every design counted."""
    verified: dict[str, Any] | None = None
    """The latest `verify` of a proposal set of the same generalist and search settings, if any
    (out of sample; sgmorph.design.checks.latest_verify)."""

    @property
    def spearman_within_graph(self) -> float | None:
        return self.within.spearman

    @property
    def graphs_within(self) -> int:
        return self.within.graphs

    @property
    def verdict(self) -> str:
        tau = self.within.kendall_tau_b_interval
        return verdict(self.within.kendall_tau_b, (tau.low, tau.high), self.designs)

    @property
    def note(self) -> str:
        """A plain sentence on what the figures can be trusted for."""
        if self.designs == 0:
            return ("in-sample: no stored design has evaluation episodes (sgmorph verify measures the advice; "
                    "collect --policy specialist --deterministic --purpose evaluation measures a stored design)")
        if self.designs < MIN_DESIGNS:
            return (f"in-sample: only {self.designs} stored designs have evaluation episodes: too few designs to tell "
                    f"(need {MIN_DESIGNS})")
        if self.within.kendall_tau_b is None:
            return (f"in-sample: no graph has {MIN_DESIGNS_PER_GRAPH}+ evaluated designs with a spread of scores "
                    "and returns: too few designs to tell")
        return (f"in-sample over {self.designs} evaluated stored designs ({self.graphs_within} graphs with "
                f"{MIN_DESIGNS_PER_GRAPH}+): {self.verdict}")

    def to_json(self) -> dict[str, Any]:
        v = self.verified
        return {"in_sample": True, "spearman": self.spearman, "spearman_interval": self.spearman_interval.to_json(),
                "spearman_within_graph": self.within.spearman,
                "spearman_within_graph_interval": self.within.spearman_interval.to_json(),
                "rank": self.within.to_json(),
                "designs": self.designs, "graphs_within": self.graphs_within, "min_episodes": self.min_episodes,
                "verdict": self.verdict, "note": self.note,
                "verify": None if v is None else {k: v.get(k) for k in (
                    "verify_id", "proposal_set", "controls_from", "pairs", "wins", "win_rate", "win_rate_interval",
                    "p_value", "median_difference", "median_difference_interval", "ratio", "arms", "rank",
                    "spearman_within_graph")}}


def rank_agreement(rows: Sequence[dict[str, Any]], min_episodes: int,
                   verified: dict[str, Any] | None = None) -> Calibration:
    """Calibration of rows with "morphology", "score" and "achieved"."""
    rows = tuple(rows)
    graphs = [r["morphology"] for r in rows]
    score = [r["score"] for r in rows]
    achieved = [r["achieved"] for r in rows]
    spearman, interval = (overall_rank_correlation(graphs, score, achieved) if len(rows) >= MIN_DESIGNS
                          else (None, Interval(None, None)))
    return Calibration(spearman, interval, within_graph_agreement(graphs, score, achieved, MIN_DESIGNS_PER_GRAPH),
                       len(rows), min_episodes, rows, verified)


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

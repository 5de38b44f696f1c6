"""How far the advisor can be trusted: does o(ξ, G) order the stored designs the way their
achieved performance orders them?

A design's *performance* is its best episodic return (`performance`), the statistic of the
paper's Fig. 3 and the GNN-predictor's dataset; `sgmorph report` uses the same function.
The in-sample calibration of `propose` is Spearman's ρ between the objective under the
current generalist and the performance of every stored design with at least `min_episodes`
episodes: over all of them, and within graphs (the mean over graphs with at least
MIN_DESIGNS_PER_GRAPH such designs), since ordering graphs by their number of joints alone
can make the overall ρ look good.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from sgmorph.morphology import Morphology
from sgmorph.store.catalog import sql_str

MIN_DESIGNS = 5
"""Below this many designs a rank correlation says next to nothing: it is reported as None."""
MIN_DESIGNS_PER_GRAPH = 3
"""A graph counts towards the within-graph ρ with at least this many designs."""
DEFAULT_MIN_EPISODES = 3
"""Episodes a stored design needs before its best return counts as its performance."""


def performance(returns: Sequence[float]) -> float:
    """A design's achieved performance: its best episodic return."""
    return float(max(returns))


def spearman(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Spearman's rank correlation (average ranks for ties); None for fewer than 3 pairs or a
    side without spread."""
    if len(x) != len(y):
        raise ValueError("spearman needs pairs")
    if len(x) < 3:
        return None
    rx, ry = _ranks(np.asarray(x, dtype=np.float64)), _ranks(np.asarray(y, dtype=np.float64))
    if rx.std() == 0 or ry.std() == 0:
        return None
    return float(np.corrcoef(rx, ry)[0, 1])


def _ranks(v: np.ndarray) -> np.ndarray:
    """Ranks 1..n of v, ties sharing their average rank."""
    order = np.argsort(v, kind="stable")
    ranks = np.empty(len(v))
    ranks[order] = np.arange(1, len(v) + 1)
    for value in np.unique(v):
        tied = v == value
        ranks[tied] = ranks[tied].mean()
    return ranks


@dataclass(frozen=True)
class Calibration:
    """ρ between predicted score and achieved performance over stored designs."""

    spearman: float | None
    spearman_within_graph: float | None
    designs: int
    graphs_within: int
    min_episodes: int
    rows: tuple[dict[str, Any], ...]
    """(morphology, design_id, episodes, score, performance) of every design counted."""

    @property
    def note(self) -> str:
        """A plain sentence on what the figures can be trusted for."""
        if self.designs < MIN_DESIGNS:
            return (f"only {self.designs} stored designs have {self.min_episodes}+ episodes: "
                    f"too few for ρ to mean anything (need {MIN_DESIGNS})")
        if self.spearman_within_graph is None:
            return f"no graph has {MIN_DESIGNS_PER_GRAPH}+ such designs: ρ within graphs is unknown"
        return f"over {self.designs} stored designs ({self.graphs_within} graphs with {MIN_DESIGNS_PER_GRAPH}+ designs)"

    def to_json(self) -> dict[str, Any]:
        return {"spearman": self.spearman, "spearman_within_graph": self.spearman_within_graph,
                "designs": self.designs, "graphs_within": self.graphs_within,
                "min_episodes": self.min_episodes, "note": self.note}


def rank_agreement(rows: Sequence[dict[str, Any]], min_episodes: int) -> Calibration:
    """Calibration of rows with "morphology", "score" and "performance" (and "episodes")."""
    rows = tuple(rows)
    overall = spearman([r["score"] for r in rows], [r["performance"] for r in rows]) if len(rows) >= MIN_DESIGNS else None
    within = []
    for graph in sorted({r["morphology"] for r in rows}):
        group = [r for r in rows if r["morphology"] == graph]
        if len(group) >= MIN_DESIGNS_PER_GRAPH:
            rho = spearman([r["score"] for r in group], [r["performance"] for r in group])
            if rho is not None:
                within.append(rho)
    return Calibration(overall, float(np.mean(within)) if within else None, len(rows), len(within), min_episodes, rows)


def stored_performance(store: Any, morphology: Morphology, min_episodes: int) -> list[dict[str, Any]]:
    """Every stored design of a graph with at least `min_episodes` episodes: design_id, design,
    episodes and performance."""
    rows = store.query(
        'SELECT design_id, any_value(design) AS design, count(*) AS episodes, list("return") AS returns '
        f"FROM episodes WHERE family = {sql_str(morphology.family)} AND morphology = {sql_str(morphology.id)} "
        "GROUP BY design_id ORDER BY design_id"
    )
    return [{"morphology": morphology.id, "design_id": r["design_id"], "design": [float(v) for v in r["design"]],
             "episodes": int(r["episodes"]), "performance": performance(r["returns"])}
            for r in rows if int(r["episodes"]) >= min_episodes]


def calibrate(
    store: Any,
    pool: Sequence[Morphology],
    score: Callable[[Morphology, np.ndarray], np.ndarray],
    min_episodes: int = DEFAULT_MIN_EPISODES,
) -> Calibration:
    """In-sample calibration over the stored designs of the pool's graphs; score(morphology,
    designs [P, dim]) -> [P] is the objective the advisor ranks with."""
    rows = []
    for morphology in pool:
        stored = stored_performance(store, morphology, min_episodes)
        if not stored:
            continue
        scores = score(morphology, np.array([r["design"] for r in stored], dtype=np.float64))
        rows += [{**r, "score": float(s)} for r, s in zip(stored, scores)]
    return rank_agreement(rows, min_episodes)

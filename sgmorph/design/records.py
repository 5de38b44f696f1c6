"""The records of `propose`: the optimised candidate of each graph, the generalist that scored
them and the ranked proposal, with the JSON rows it prints and the rows the store keeps."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from sgmorph.design.calibration import Calibration
from sgmorph.design.pso import PSOResult
from sgmorph.design.region import far_from_data
from sgmorph.design.settings import SearchSettings
from sgmorph.design.trust import Convergence
from sgmorph.morphology import Morphology

if TYPE_CHECKING:
    from sgmorph.design.learned import Advice


@dataclass(frozen=True)
class Candidate:
    """One graph of the pool with its optimised design."""

    morphology: Morphology
    design: np.ndarray
    score: float
    uncertainty: float
    """Twin gap: mean over the states of max_k Q_k - min_k Q_k."""
    support: dict[str, Any]
    """data_support() of the design."""
    search: PSOResult
    states_seed: int = 0
    """Seed of the subset of stored states the graph's objective averaged over (objective_states)."""

    def row(self, rank: int) -> dict[str, Any]:
        """The JSON row of `propose --json`, without the model and the calibration."""
        m = self.morphology
        return {
            "rank": rank,
            "env": m.family,
            "morphology": m.id,
            "dof": m.dof,
            "design": [float(v) for v in self.design],
            "params": m.design_space.as_dict(self.design),
            "score": float(self.score),
            "uncertainty": float(self.uncertainty),
            "experience": {"episodes": self.support["episodes"], "designs": self.support["designs"]},
            "nearest_stored": self.support["nearest"],
            "far_from_data": far_from_data(self.support),
        }


@dataclass(frozen=True)
class GeneralistInfo:
    """The generalist that scored: its id, whether its training was interrupted, its convergence."""

    model_id: str
    interrupted: bool
    convergence: Convergence

    def warnings(self, family: str) -> list[str]:
        """Plain lines on what limits this generalist's advice (empty when nothing does)."""
        lines = []
        if self.interrupted:
            lines.append(f"the generalist {self.model_id} was interrupted before its planned updates "
                         f"(`sgmorph train-generalist --env {family} --resume` continues it)")
        advice = self.convergence.advice(family)
        if advice is not None:
            lines.append(advice)
        return lines

    def to_json(self) -> dict[str, Any]:
        return {"model_id": self.model_id, "interrupted": self.interrupted, "convergence": self.convergence.to_json()}


@dataclass(frozen=True)
class Proposal:
    """The ranked candidates (best first), the selected rank, the generalist that scored them and
    the objective's in-sample calibration."""

    family: str
    generalist: GeneralistInfo
    ranking: list[Candidate]
    selected: int
    settings: SearchSettings = field(default_factory=SearchSettings)
    proposal_set: str | None = None
    calibration: Calibration | None = None
    advice: Advice | None = None
    """Which advisor ranked and the data each graph had (sgmorph.design.learned)."""

    @property
    def model_id(self) -> str:
        return self.generalist.model_id

    def rows(self, top: int | None = None) -> list[dict[str, Any]]:
        """JSON rows of the best `top` candidates (all by default), best first; the selected one
        is marked (and always included), and so is each candidate whose score is within the twin
        gap of the next one's (`within_twin_gap`, see twin_gap_ties)."""
        keep = self.ranking if top is None else self.ranking[: max(top, 0)]
        ranks = list(range(1, len(keep) + 1))
        if self.selected not in ranks:
            ranks.append(self.selected)
        margins, ties = twin_gap_ties(self.ranking)
        return [
            {**self.ranking[r - 1].row(r), "model": self.model_id, "selected": r == self.selected,
             "margin_to_next": margins[r - 1], "within_twin_gap": ties[r - 1]} for r in ranks
        ]

    def record_rows(self, top: int | None = None, **extra: Any) -> list[dict[str, Any]]:
        """The rows of the store's `proposals` table for the best `top` candidates (all by
        default): the JSON rows with family and model_id named as the table names them, plus
        the search settings, the seed of the graph's states (so that `verify` scores on the same
        states) and `extra`."""
        out = []
        for row in self.rows(top):
            row["family"], row["model_id"] = row.pop("env"), row.pop("model")
            states_seed = self.ranking[row["rank"] - 1].states_seed
            out.append({**row, "search": self.settings.to_json(), "states_seed": states_seed, **extra})
        return out

    def shortfall(self, top: int, graphs_given: bool = False) -> str | None:
        """One line when fewer than `top` candidates could be ranked (one per graph with stored
        episodes, or per graph named in --graphs); None otherwise."""
        n = len(self.ranking)
        if n >= top:
            return None
        which = "were named in --graphs" if graphs_given else f"of {self.family} have stored episodes"
        return (f"{n} candidate{'s' if n != 1 else ''}, not --top {top}: one per graph, and only {n} "
                f"graph{'s' if n != 1 else ''} {which}")


def twin_gap_ties(ranking: Sequence[Candidate]) -> tuple[list[float | None], list[bool]]:
    """Per ranked candidate: its score minus the next one's (None for the last), and whether
    that margin is smaller than the twin gap of either of the two. The twin gap is how much
    the generalist's two Q heads disagree; a smaller margin means their order is not resolved."""
    margins: list[float | None] = []
    ties = []
    for this, after in zip(ranking, list(ranking[1:]) + [None]):
        if after is None:
            margins.append(None)
            ties.append(False)
            continue
        margin = float(this.score - after.score)
        margins.append(margin)
        ties.append(margin < max(this.uncertainty, after.uncertainty))
    return margins, ties


def score_ties(scores: Sequence[float], gaps: Sequence[float]) -> list[bool]:
    """Per design: whether its score is within the twin gap (its own or the other's) of another
    design's score, so that the generalist does not resolve their order (`score`, `landscape`)."""
    s, g = np.asarray(scores, dtype=np.float64), np.asarray(gaps, dtype=np.float64)
    close = np.abs(s[:, None] - s[None, :]) < np.maximum(g[:, None], g[None, :])
    np.fill_diagonal(close, False)
    return [bool(v) for v in close.any(axis=1)]

"""How far to trust the advisor, in plain words: how converged the generalist's critic is,
how far a design is from the data, and a verdict on a within-graph rank agreement."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

CONVERGED = 0.95
"""Share of its fixed point from which the critic counts as converged (critic_convergence)."""
FAR_FROM_DATA = 0.5
"""A design farther than this from every stored design of its graph (RMS over parameters in
normalised [-1, 1] units: 0.5 is a quarter of each parameter's range on average) is an
extrapolation of the generalist, and flagged."""
USEFUL_TAU = 0.4
"""Within-graph Kendall's τ-b from which a rank agreement is called useful (its interval must also
be above 0). For bivariate-normal score and achieved, τ = 2/π asin r and Spearman's
ρ = 6/π asin(r/2): τ 0.4 is Pearson's r 0.59 and Spearman's ρ 0.57 (ρ 0.5 would be τ 0.35),
so the bar asks a little more than "ρ 0.5" and reads the statistic for what it is."""
MIN_DESIGNS = 5
"""Below this many designs a rank correlation says next to nothing: no verdict."""


def critic_convergence(updates: int, tau: float, gamma: float) -> float:
    """Estimated share of its fixed point that a bootstrapped critic has reached after `updates`
    updates with Polyak rate `tau` and discount `gamma`: 1 - gamma^(tau * updates).

    The target network moves a share tau of the way to the online critic per update, so about
    tau * updates Bellman backups have propagated, and a value with horizon 1 / (1 - gamma)
    has gathered 1 - gamma^backups of its discounted sum. A rough model (it ignores the fit
    of each backup), enough to say "train on" when the figure is far below 1."""
    return 1.0 - gamma ** (tau * max(updates, 0))


def updates_to_converge(tau: float, gamma: float, share: float = CONVERGED) -> int:
    """Updates after which critic_convergence reaches `share`."""
    return int(math.ceil(math.log(1.0 - share) / (tau * math.log(gamma))))


@dataclass(frozen=True)
class Convergence:
    """The critic convergence estimate of one generalist, with what to do about it."""

    updates: int
    tau: float
    gamma: float

    @property
    def share(self) -> float:
        return critic_convergence(self.updates, self.tau, self.gamma)

    @property
    def converged(self) -> bool:
        return self.share >= CONVERGED

    def advice(self, family: str) -> str | None:
        """One line on what to do when the critic is far from converged; None when it is not."""
        if self.converged:
            return None
        more = updates_to_converge(self.tau, self.gamma) - self.updates
        return (f"the generalist's critic is about {self.share:.0%} converged ({self.updates} updates at τ {self.tau:g}, "
                f"γ {self.gamma:g}; {CONVERGED:.0%} takes about {more} more): its scores understate sustained speed; "
                f"train on with `sgmorph train-generalist --env {family} --resume --iterations {more}`")

    def to_json(self) -> dict[str, Any]:
        return {"updates": self.updates, "tau": self.tau, "gamma": self.gamma, "share": self.share,
                "converged": self.converged}


def convergence_of(meta: dict[str, Any]) -> Convergence:
    """The convergence estimate of a generalist from its model.json (meta of load_generalist)."""
    graph_sac = meta.get("config", {}).get("graph_sac", {})
    updates = int(meta.get("iterations_total", meta.get("iterations", 0)) or 0)
    return Convergence(updates, float(graph_sac.get("tau", 0.01)), float(graph_sac.get("gamma", 0.975)))


def verdict(tau: float | None, interval: tuple[float | None, float | None], designs: int) -> str:
    """"too few designs to tell", "weak" or "useful" for a within-graph Kendall's τ-b."""
    low = interval[0]
    if tau is None or designs < MIN_DESIGNS or low is None:
        return "too few designs to tell"
    if tau >= USEFUL_TAU and low > 0:
        return "useful"
    return "weak"

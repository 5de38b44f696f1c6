"""How far to trust the advisor, in plain words: how converged the generalist's critic is,
how far a design is from the data, and a verdict on a rank correlation."""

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
USEFUL_RHO = 0.5
"""Within-graph ρ from which a calibration is called useful (its interval must also be above 0)."""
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


def verdict(rho: float | None, interval: tuple[float | None, float | None], designs: int) -> str:
    """"too few designs to tell", "weak" or "useful" for a within-graph rank correlation."""
    low = interval[0]
    if rho is None or designs < MIN_DESIGNS or low is None:
        return "too few designs to tell"
    if rho >= USEFUL_RHO and low > 0:
        return "useful"
    return "weak"

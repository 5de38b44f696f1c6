"""What `sgmorph verify` is asked (VerifyRequest), the training budget of its designs (Budget)
and its control arms: plain records without numpy, torch or the store, so that the CLI builds
verify's options and defaults from them at every start (sgmorph.design.verify runs a check)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from sgmorph.config import SACConfig
from sgmorph.errors import VerifyError

CONTROL_ARMS = ("uniform", "near-data", "best-stored")
"""The kinds of control a check can train next to its proposals."""
DEFAULT_CONTROL_ARMS = CONTROL_ARMS
"""All three: each answers another question (docs/advisor.md, "verify"), and the controls of a
graph are trained once per store and budget, whatever the number of checks."""


@dataclass(frozen=True)
class Budget:
    """What every design of a check is trained with, from scratch."""

    episodes: int = 8
    """Training episodes (the specialist acts with exploration noise and learns after each)."""
    updates: int = 32
    """SAC updates after each training episode."""
    max_steps: int = 150
    """Steps per episode, training and evaluation alike (the stated episode length)."""
    eval_episodes: int = 3
    """Deterministic evaluation episodes whose mean return is the design's evaluation return."""

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if value < 1:
                raise VerifyError(f"--{name.replace('_', '-')} must be at least 1, got {value}")


@dataclass
class VerifyRequest:
    """What `sgmorph verify` was asked: a proposal set or designs, controls, seeds, a budget and the
    SAC settings of the trainings."""

    family: str | None = None
    proposal_set: str | None = None
    morphology: str | None = None
    designs: list[list[float]] = field(default_factory=list)
    controls: int = 2
    """Random designs of the proposal's graph per proposal, per random arm (uniform, near-data)."""
    seeds: list[int] = field(default_factory=lambda: [0, 1])
    """Training seeds: every design is trained once per seed."""
    control_seed: int = 0
    budget: Budget = field(default_factory=Budget)
    controls_from: tuple[str, ...] = DEFAULT_CONTROL_ARMS
    """The control arms (CONTROL_ARMS; sgmorph.design.controls draws them)."""
    sac: SACConfig = field(default_factory=SACConfig)
    """The SAC settings every design is trained with (`--set sac.NAME=VALUE`; sac_settings)."""

"""The policies `collect` can run, built by name: random actions, a specialist trained online
by SAC, or a stored specialist (`collect --policy random|sac|specialist`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from sgmorph.collect import Policy, RandomPolicy
from sgmorph.config import LearningConfig
from sgmorph.morphology import Morphology
from sgmorph.store import Store

if TYPE_CHECKING:
    import torch

POLICIES = ("random", "sac", "specialist")
"""The kinds of build_policy."""


@dataclass(frozen=True)
class PolicyOptions:
    """What a kind of policy takes besides the robot (each only by the kinds named)."""

    model: str | None = None
    """specialist: model id of the stored specialist."""
    deterministic: bool = False
    """specialist: act with the mean action instead of sampling."""
    train_iters: int | None = None
    """sac: updates after each episode (default: the config's sac.train_iters)."""
    from_generalist: bool = False
    """sac: start from the specialist distilled for this design, or distill one now."""


def policy_design(kind: str, store: Store, morphology: Morphology, design: list[float] | str | None,
                  options: PolicyOptions, seed: int | None = None) -> list[float] | str:
    """The design a policy of `kind` runs on: the given values (checked against the robot), a
    stored specialist's own design when none is given, a seeded sample for `sac` given
    "random" (it trains for one design), else "random" (collect samples it)."""
    if design is None:
        if kind == "specialist":
            from sgmorph.rl.specialist_policy import stored_design

            return stored_design(store, str(options.model))
        design = "random"
    if design == "random":
        return morphology.design_space.sample(seed=seed).tolist() if kind == "sac" else "random"
    return morphology.validate_design(design).tolist()


def build_policy(kind: str, store: Store, morphology: Morphology, design: list[float] | str,
                 options: PolicyOptions, config: LearningConfig, seed: int | None = None,
                 distill_progress: Callable[[int, dict[str, float]], Any] | None = None,
                 device: torch.device | None = None) -> Policy:
    """The policy of `kind` (one of POLICIES) for `morphology` with `design` (policy_design's).
    Only `sac` trains, on `device` (default: the CPU); a random policy loads no torch."""
    if kind == "sac":
        from sgmorph.nn.device import CPU
        from sgmorph.rl.specialist_policy import specialist_policy

        return specialist_policy(store, morphology, np.asarray(design), config, train_iters=options.train_iters,
                                 from_generalist=options.from_generalist, seed=seed,
                                 distill_progress=distill_progress, device=device or CPU)
    if kind == "specialist":
        from sgmorph.rl.specialist_policy import stored_specialist_policy

        return stored_specialist_policy(store, morphology, str(options.model), options.deterministic, seed)
    if kind == "random":
        return RandomPolicy(morphology.dof, seed)
    raise ValueError(f"unknown policy kind {kind!r} (known: {', '.join(POLICIES)})")

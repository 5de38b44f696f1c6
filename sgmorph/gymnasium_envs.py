"""The shipped families as gymnasium environments: after `import sgmorph`,
`gymnasium.make("sgmorph/halfcheetah-v0", morphology="hc4", design=[...])` builds a MorphEnv.

Gymnasium (1.x) loads no plugins through package entry points; `gymnasium.make` imports the
module named before a colon instead, so `gymnasium.make("sgmorph:sgmorph/halfcheetah-v0", ...)`
works without importing sgmorph first. Registering imports gymnasium only: PyBullet and the
env load when an env is first made."""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import gymnasium as gym

from sgmorph.morphology.spec import BUILTIN_FAMILIES

if TYPE_CHECKING:
    from sgmorph.sim.env import MorphEnv

NAMESPACE = "sgmorph"


def env_id(family: str) -> str:
    """The gymnasium id of a shipped family: sgmorph/<family>-v0."""
    return f"{NAMESPACE}/{family}-v0"


def make(family: str, morphology: str, design: Sequence[float] | str, seed: int | None = None,
         render_mode: str | None = None) -> MorphEnv:
    """gymnasium's entry point: the env of one graph (`morphology`, its id) of `family` with
    `design` (values in the order of the design parameters, or 'random', drawn with `seed`)."""
    from sgmorph.sim.env import make_env

    return make_env(family, morphology, design, seed, render_mode)


def register_envs() -> None:
    """Register sgmorph/<family>-v0 for every shipped family (again: no change)."""
    for family in BUILTIN_FAMILIES:
        if env_id(family) not in gym.registry:
            gym.register(env_id(family), entry_point=make, kwargs={"family": family})

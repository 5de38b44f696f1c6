"""The shipped families as gymnasium environments: after `import sgmorph`,
`gymnasium.make("sgmorph/halfcheetah-v0", morphology="hc4", design=[...])` builds a MorphEnv.

Gymnasium (1.x) loads no plugins through package entry points; `gymnasium.make` imports the
module named before a colon instead, so `gymnasium.make("sgmorph:sgmorph/halfcheetah-v0", ...)`
works without importing sgmorph first. `import sgmorph` does not import gymnasium itself (the
command line starts without it): the envs are registered when gymnasium is imported, or at
once if it already is (register_with_gymnasium). PyBullet and the env load when an env is
first made."""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from types import ModuleType
from typing import TYPE_CHECKING, Sequence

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
    import gymnasium as gym

    from sgmorph.morphology.spec import BUILTIN_FAMILIES

    for family in BUILTIN_FAMILIES:
        if env_id(family) not in gym.registry:
            gym.register(env_id(family), entry_point=make, kwargs={"family": family})


class _RegisterOnImport(importlib.abc.MetaPathFinder):
    """Finds gymnasium as Python would, and runs register_envs once its module has loaded."""

    def find_spec(self, name: str, path: Sequence[str] | None, target: ModuleType | None = None):  # type: ignore[no-untyped-def]
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is not None and spec.loader is not None:
            spec.loader = _ThenRegister(spec.loader)
        return spec


class _ThenRegister(importlib.abc.Loader):
    """A loader that executes the module with `loader`, then registers the envs."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self.loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self.loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self.loader.exec_module(module)
        register_envs()


def register_with_gymnasium() -> None:
    """Register the envs now if gymnasium is imported, else as soon as it is."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _RegisterOnImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterOnImport())

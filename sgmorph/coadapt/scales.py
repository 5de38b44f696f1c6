"""How big a co-adaptation run is: the paper's settings and two smaller ones (`--scale`).

A Scale is the run's own counts (episodes, cycles, the search's particles...) plus
overrides of the learning core's settings by their names in sgmorph.config
(`sac.train_iters`, `graph_sac.iters_per_episode`, `distill.iterations`,
`distill.dataset_size`, ...). Every count is also a flag of `sgmorph coadapt` (underscores
become dashes) and every override a `--set`, so `--scale small --set sac.train_iters=200` is
the small scale with 200 specialist updates per episode.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any, Mapping

from sgmorph.config import DEFAULT_PARTICLES, DEFAULT_PSO_ITERS, ConfigError, LearningConfig, setting, with_overrides
from sgmorph.errors import SgmorphError
from sgmorph.morphology.physics import EPISODE_STEPS


class ScaleError(SgmorphError):
    """An unknown scale name or a value that makes no sense (e.g. zero episodes)."""


NOT_OVERRIDDEN = ("precision",)
"""Settings a scale leaves alone: a run's precision is its own flag (--precision), for every section."""


@dataclass(frozen=True)
class Scale:
    """Counts of one run of Algorithm 1 (paper, "Comparisons and Ablation Study") and the
    learning settings it overrides (the paper's scale overrides none)."""

    initial_episodes: int = setting(50, "Episodes on each design of the initial pool (2 random designs per graph).")
    episodes_per_design: int = setting(100, "Episodes on each design built after the initial pool.")
    cycles: int = setting(
        50, "Design cycles after the initial pool (exploitation and exploration alternate: 25 + 25).")
    max_steps: int = setting(EPISODE_STEPS, "Steps per episode.")
    gnn_start_fraction: float = setting(
        0.75, "The generalist starts training once this share of the initial pool's designs is stored.")
    gnn_pretrain_iters: int = setting(
        0, "Generalist updates on the experience stored so far before it first advises (the first cycle after the "
           "initial pool), so that it is trained before it ranks designs.")
    particles: int = setting(DEFAULT_PARTICLES, "PSO particles per graph.")
    pso_iters: int = setting(DEFAULT_PSO_ITERS, "PSO iterations per graph.")
    start_states: int = setting(64, "Start states s0 per graph in the design objective.")
    checkpoint_every: int = setting(
        25, "Specialist and generalist checkpoints every this many episodes of a design (for resuming).")
    graphs: int = setting(0, "Use only the first `graphs` graphs of the family (0: all of them).")
    learning: Mapping[str, Any] = field(default_factory=dict, hash=False)
    """Overrides of the learning core's settings, by their sgmorph.config names ('sac.train_iters')."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name == "learning":
                continue
            value = getattr(self, f.name)
            low = 0 if f.name in ("graphs", "cycles", "gnn_pretrain_iters") else 1
            if f.name == "gnn_start_fraction":
                if not 0.0 <= value <= 1.0:
                    raise ScaleError(f"--gnn-start-fraction must be in [0, 1], got {value}")
            elif value < low:
                raise ScaleError(f"--{f.name.replace('_', '-')} must be at least {low}, got {value}")
        refused = sorted(k for k in self.learning if k.rsplit(".", 1)[-1] in NOT_OVERRIDDEN)
        if refused:
            raise ScaleError(f"a scale does not set {', '.join(refused)}: give --precision")
        try:
            config = with_overrides(LearningConfig(), self.learning)
        except ConfigError as exc:
            raise ScaleError(str(exc)) from None
        canonical = {k: _value(config, k) for k in sorted(self.learning)}  # "32" given as text is the number 32
        object.__setattr__(self, "learning", canonical)

    def config(self, precision: str = "auto") -> LearningConfig:
        """The paper's hyperparameters with this scale's overrides, and one precision for all."""
        every = {f"{section}.precision": precision for section in ("sac", "graph_sac", "distill")}
        return with_overrides(LearningConfig(), {**self.learning, **every})

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every value."""
        return {**{f.name: getattr(self, f.name) for f in dataclasses.fields(self)}, "learning": dict(self.learning)}

    def digest(self) -> str:
        """Short hash of every value (names a run whose values differ from a named scale)."""
        return hashlib.sha1(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:8]


def _value(config: LearningConfig, key: str) -> Any:
    """The setting 'section.key' of `config`, as JSON has it (tuples as lists)."""
    node: Any = config
    for part in key.split("."):
        node = getattr(node, part)
    return list(node) if isinstance(node, tuple) else node


PRETRAIN_SMALL = 400
"""The small scale's pretraining: docs/coadapt.md, "The generalist before it advises", says how it was chosen."""

SCALES: dict[str, Scale] = {
    "paper": Scale(),
    "small": Scale(initial_episodes=4, episodes_per_design=6, cycles=8, max_steps=150, gnn_pretrain_iters=PRETRAIN_SMALL,
                   particles=16, pso_iters=8, start_states=16, checkpoint_every=3, graphs=4,
                   learning={"sac.train_iters": 32, "graph_sac.iters_per_episode": 3, "distill.iterations": 300,
                             "distill.dataset_size": 5_000}),
    "tiny": Scale(initial_episodes=2, episodes_per_design=2, cycles=2, max_steps=40, gnn_pretrain_iters=4, particles=6,
                  pso_iters=2, start_states=4, checkpoint_every=1, graphs=2,
                  learning={"sac.train_iters": 8, "graph_sac.iters_per_episode": 2, "distill.iterations": 20,
                            "distill.dataset_size": 500}),
}


def make_scale(name: str, learning: Mapping[str, Any] | None = None, **counts: Any) -> Scale:
    """The named scale with the given counts replaced (None values are ignored) and the given
    learning settings overriding its own."""
    if name not in SCALES:
        raise ScaleError(f"unknown scale {name!r} (known: {', '.join(SCALES)})")
    changes = {k: v for k, v in counts.items() if v is not None}
    unknown = set(changes) - {f.name for f in dataclasses.fields(Scale)} | ({"learning"} & set(changes))
    if unknown:
        raise ScaleError(f"unknown scale values: {', '.join(sorted(unknown))}")
    base = SCALES[name]
    return dataclasses.replace(base, **changes, learning={**base.learning, **(learning or {})})

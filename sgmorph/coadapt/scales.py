"""How big a co-adaptation run is: the paper's settings and two smaller ones (`--scale`).

Every field is also a flag of `sgmorph coadapt` (underscores become dashes), so
`--scale small --mlp-iters 200` is the small scale with 200 specialist updates per episode.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

from sgmorph.errors import SgmorphError


def knob(default: Any, help: str) -> Any:
    """A field of Scale with its default and the help of its flag."""
    return field(default=default, metadata={"help": help})


class ScaleError(SgmorphError):
    """An unknown scale name or a value that makes no sense (e.g. zero episodes)."""


@dataclass(frozen=True)
class Scale:
    """Counts of one run of Algorithm 1 (paper, "Comparisons and Ablation Study")."""

    initial_episodes: int = knob(50, "Episodes on each design of the initial pool (2 random designs per graph).")
    episodes_per_design: int = knob(100, "Episodes on each design built after the initial pool.")
    cycles: int = knob(
        50, "Design cycles after the initial pool (exploitation and exploration alternate: 25 + 25).")
    max_steps: int = knob(600, "Steps per episode.")
    mlp_iters: int = knob(1000, "Specialist (MLP SAC) updates after each episode.")
    gnn_iters: int = knob(100, "Generalist (Graph-SAC) updates after each episode.")
    gnn_start_fraction: float = knob(
        0.75, "The generalist starts training once this share of the initial pool's designs is stored.")
    gnn_pretrain_iters: int = knob(
        0, "Generalist updates on the experience stored so far before it first advises (the first cycle after the "
           "initial pool), so that it is trained before it ranks designs.")
    distill_iters: int = knob(20_000, "GNN-to-MLP transfer updates for a new design.")
    distill_states: int = knob(200_000, "Imagined states of the transfer.")
    particles: int = knob(80, "PSO particles per graph.")
    pso_iters: int = knob(50, "PSO iterations per graph.")
    start_states: int = knob(64, "Start states s0 per graph in the design objective.")
    checkpoint_every: int = knob(
        25, "Specialist and generalist checkpoints every this many episodes of a design (for resuming).")
    graphs: int = knob(0, "Use only the first `graphs` graphs of the family (0: all of them).")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            low = 0 if f.name in ("graphs", "cycles", "gnn_iters", "mlp_iters", "gnn_pretrain_iters") else 1
            if f.name == "gnn_start_fraction":
                if not 0.0 <= value <= 1.0:
                    raise ScaleError(f"--gnn-start-fraction must be in [0, 1], got {value}")
            elif value < low:
                raise ScaleError(f"--{f.name.replace('_', '-')} must be at least {low}, got {value}")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every value."""
        return dataclasses.asdict(self)

    def digest(self) -> str:
        """Short hash of every value (names a run whose values differ from a named scale)."""
        return hashlib.sha1(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:8]


PRETRAIN_SMALL = 400
"""The small scale's pretraining: docs/coadapt.md, "The generalist before it advises", says how it was chosen."""

SCALES: dict[str, Scale] = {
    "paper": Scale(),
    "small": Scale(
        initial_episodes=4,
        episodes_per_design=6,
        cycles=8,
        max_steps=150,
        mlp_iters=32,
        gnn_iters=3,
        gnn_pretrain_iters=PRETRAIN_SMALL,
        distill_iters=300,
        distill_states=5_000,
        particles=16,
        pso_iters=8,
        start_states=16,
        checkpoint_every=3,
        graphs=4,
    ),
    "tiny": Scale(
        initial_episodes=2,
        episodes_per_design=2,
        cycles=2,
        max_steps=40,
        mlp_iters=8,
        gnn_iters=2,
        gnn_pretrain_iters=4,
        distill_iters=20,
        distill_states=500,
        particles=6,
        pso_iters=2,
        start_states=4,
        checkpoint_every=1,
        graphs=2,
    ),
}


def make_scale(name: str, **overrides: Any) -> Scale:
    """The named scale with the given values replaced (None values are ignored)."""
    if name not in SCALES:
        raise ScaleError(f"unknown scale {name!r} (known: {', '.join(SCALES)})")
    changes = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(changes) - {f.name for f in dataclasses.fields(Scale)}
    if unknown:
        raise ScaleError(f"unknown scale values: {', '.join(sorted(unknown))}")
    return dataclasses.replace(SCALES[name], **changes)

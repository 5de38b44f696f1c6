"""Design parameters pinned by the user (`--fix bthigh.length=0.4`): the optimisers search
only the free ones, in the normalised space [-1, 1]^free of the design space."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgmorph.errors import AdvisorError
from sgmorph.morphology import DesignSpace


@dataclass(frozen=True)
class PinnedSpace:
    """A design space with some parameters held at fixed values."""

    space: DesignSpace
    pinned: dict[str, float]

    def __post_init__(self) -> None:
        names = self.space.names
        for name, value in self.pinned.items():
            if name not in names:
                raise AdvisorError(f"--fix {name}: this morphology has no such parameter (it has {', '.join(names)})")
            i = names.index(name)
            lo, hi = self.space.low[i], self.space.high[i]
            if not lo <= value <= hi:
                raise AdvisorError(f"--fix {name}={value:g} is outside [{lo:g}, {hi:g}]")

    @property
    def free(self) -> np.ndarray:
        """Indices of the free parameters in the design vector."""
        return np.array([i for i, n in enumerate(self.space.names) if n not in self.pinned], dtype=np.int64)

    @property
    def num_free(self) -> int:
        return int(self.free.size)

    def designs(self, unit: np.ndarray) -> np.ndarray:
        """Free parameters in [-1, 1], [P, free] -> full designs [P, dim] (pinned values inserted)."""
        unit = np.asarray(unit, dtype=np.float64)
        # with nothing free, reshape(-1, 0) is ambiguous: one row per given row
        unit = np.clip(unit.reshape(-1, self.num_free) if self.num_free else unit.reshape(len(unit), 0), -1.0, 1.0)
        full_unit = np.zeros((unit.shape[0], self.space.dim))
        full_unit[:, self.free] = unit
        full = self.space.denormalise(full_unit)
        for name, value in self.pinned.items():
            full[:, self.space.names.index(name)] = value
        return full

    def unit(self, designs: np.ndarray) -> np.ndarray:
        """Full designs [P, dim] -> their free parameters normalised to [-1, 1], [P, free]."""
        return self.space.normalise(np.asarray(designs, dtype=np.float64).reshape(-1, self.space.dim))[:, self.free]


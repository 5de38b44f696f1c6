"""The design-space map of the paper (Appendix "Visualizing the Performance of the Design
Space"): the objective o(ξ, G) of Eq. mopt over a 2-D PCA plane of the designs evaluated
for one graph.

PCA runs in the normalised design space [-1, 1]^dim on the evaluated designs (the graph's
stored designs and the particles of a PSO run). A grid over the plane is mapped back to
designs, clipped to the bounds, and scored in one batched objective call; the image shows
the predicted performance, the evaluated designs as markers and a dotted line where the
plane leaves the design space (outside it the values are those of the clipped designs).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from sgmorph.errors import AdvisorError
from sgmorph.morphology import DesignSpace
from sgmorph.outputs import save_figure


@dataclass(frozen=True)
class Landscape:
    """Objective values on a grid of a PCA plane of the design space."""

    title: str
    mean: np.ndarray
    """[dim] centre of the plane (normalised units)."""
    axes: np.ndarray
    """[2, dim] principal directions (normalised units)."""
    explained: np.ndarray
    """[2] share of the variance of the evaluated designs along each axis."""
    grid_x: np.ndarray
    grid_y: np.ndarray
    values: np.ndarray
    """[len(grid_y), len(grid_x)] predicted objective."""
    inside: np.ndarray
    """[len(grid_y), len(grid_x)] whether the grid point lies within the bounds before clipping."""
    markers: dict[str, np.ndarray]
    """label -> [M, 2] plane coordinates of evaluated designs."""
    best: np.ndarray
    """[2] plane coordinates of the best design."""


def pca_plane(unit: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean [dim], two principal axes [2, dim] and their explained variance shares [2] of designs
    [M, dim] (numpy SVD). Missing directions (fewer distinct designs than 2) are zero."""
    mean = unit.mean(axis=0)
    _, s, vt = np.linalg.svd(unit - mean, full_matrices=False)
    axes = np.zeros((2, unit.shape[1]))
    var = np.zeros(2)
    k = min(2, vt.shape[0])
    axes[:k] = vt[:k]
    total = float((s**2).sum())
    if total > 0:
        var[:k] = s[:k] ** 2 / total
    return mean, axes, var


def design_landscape(
    objective: Callable[[np.ndarray], np.ndarray],
    space: DesignSpace,
    evaluated: dict[str, np.ndarray],
    best: np.ndarray,
    title: str,
    resolution: int = 60,
) -> Landscape:
    """Score a resolution x resolution grid over the PCA plane of all evaluated designs.

    evaluated: label -> designs [M, dim] (raw values) to project and mark; best: a design [dim].
    """
    if space.dim < 2:
        raise AdvisorError("a design-space map needs at least two design parameters")
    unit = {k: space.normalise(np.asarray(v, dtype=np.float64).reshape(-1, space.dim)) for k, v in evaluated.items()}
    every = np.concatenate(list(unit.values()))
    mean, axes, explained = pca_plane(every)
    if not explained[1] > 0:
        raise AdvisorError("the evaluated designs span less than two dimensions: no plane to map")
    coords = {k: (u - mean) @ axes.T for k, u in unit.items()}
    span = np.concatenate(list(coords.values()))
    lo, hi = span.min(axis=0), span.max(axis=0)
    pad = 0.1 * (hi - lo)
    gx = np.linspace(lo[0] - pad[0], hi[0] + pad[0], resolution)
    gy = np.linspace(lo[1] - pad[1], hi[1] + pad[1], resolution)
    xx, yy = np.meshgrid(gx, gy)
    plane = mean + xx.reshape(-1, 1) * axes[0] + yy.reshape(-1, 1) * axes[1]  # [G*G, dim] normalised
    inside = np.all(np.abs(plane) <= 1.0 + 1e-9, axis=1).reshape(xx.shape)
    values = np.asarray(objective(space.denormalise(np.clip(plane, -1.0, 1.0)))).reshape(xx.shape)
    best_xy = (space.normalise(np.asarray(best, dtype=np.float64)) - mean) @ axes.T
    return Landscape(title, mean, axes, explained, gx, gy, values, inside, coords, best_xy)


def plot_landscape(land: Landscape, path: str | Path) -> Path:
    """Write the map as a PNG (atomically, sgmorph.outputs.write_atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 6.2), dpi=120)
    try:
        extent = (land.grid_x[0], land.grid_x[-1], land.grid_y[0], land.grid_y[-1])
        image = ax.imshow(land.values, origin="lower", extent=extent, aspect="auto", cmap="viridis")
        ax.contour(land.grid_x, land.grid_y, land.values, levels=8, colors="white", linewidths=0.5, alpha=0.6)
        if not land.inside.all():
            ax.contour(land.grid_x, land.grid_y, land.inside.astype(float), levels=[0.5], colors="black",
                       linestyles="dotted", linewidths=1.0)
            ax.plot([], [], color="black", linestyle="dotted", label="edge of the design space")
        styles: dict[str, dict[str, Any]] = {
            "stored designs": {"marker": "o", "s": 36, "facecolors": "none", "edgecolors": "white", "linewidths": 1.2},
            "PSO particles": {"marker": ".", "s": 6, "c": "black", "alpha": 0.35},
        }
        for label, xy in land.markers.items():
            ax.scatter(xy[:, 0], xy[:, 1], label=label, **styles.get(label, {"marker": "x", "c": "white"}))
        ax.scatter([land.best[0]], [land.best[1]], marker="*", s=220, c="red", edgecolors="white", label="best design")
        fig.colorbar(image, ax=ax, label="predicted performance o(ξ, G)")
        ax.set_xlabel(f"PC 1 ({100 * land.explained[0]:.0f}% of variance)")
        ax.set_ylabel(f"PC 2 ({100 * land.explained[1]:.0f}% of variance)")
        ax.set_title(land.title, fontsize=10)
        # below the axes (inside, it could hide designs), on grey so that white and black markers show
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=4, fontsize=8, facecolor="0.6", edgecolor="none")
        fig.tight_layout()
    except BaseException:
        plt.close(fig)
        raise
    return save_figure(fig, path, dpi=120)

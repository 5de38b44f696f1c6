"""The design-space map of the paper (Appendix "Visualizing the Performance of the Design
Space"): the objective o(ξ, G) of Eq. mopt over a plane of the designs of one graph.

- A graph with two design parameters is mapped over its whole design space, with the
  parameters themselves as axes: the map reads back into limb lengths directly.
- With more parameters the plane is the 2-D PCA plane of the evaluated designs (the graph's
  stored designs and the particles of a PSO run), in the normalised design space [-1, 1]^dim.
  A grid over the plane is mapped back to designs, clipped to the bounds, and scored in one
  batched objective call; the image shows a dotted line where the plane leaves the design
  space (outside it the values are those of the clipped designs), and the loadings: how far
  one unit along each principal axis moves each parameter (in [-1, 1] units).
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
    """Objective values on a grid of a plane of the design space: the two parameters' own
    (raw) values for a 2-parameter graph, else a PCA plane."""

    title: str
    names: list[str]
    """The design parameters, in design order."""
    mean: np.ndarray | None
    """[dim] centre of the PCA plane (normalised units); None when the axes are the parameters."""
    axes: np.ndarray | None
    """[2, dim] principal directions, the loadings (normalised units); None when the axes are the parameters."""
    explained: np.ndarray | None
    """[2] share of the variance of the evaluated designs along each axis (PCA)."""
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
    tie_level: float | None = None
    """The best design's score less its twin gap: above this level a design's score is within
    the twin gap of the best's, and the generalist does not resolve which is better."""

    @property
    def labels(self) -> tuple[str, str]:
        """The axis labels: parameter names, or principal axes with their share of the variance
        and their two largest loadings."""
        if self.axes is None or self.explained is None:
            return self.names[0], self.names[1]
        out = []
        for k in range(2):
            top = np.argsort(-np.abs(self.axes[k]))[:2]
            terms = " ".join(f"{self.axes[k, j]:+.2f} {self.names[j]}" for j in top)
            out.append(f"PC {k + 1} ({100 * self.explained[k]:.0f}% of variance): {terms} …")
        return out[0], out[1]

    def axes_json(self) -> list[dict[str, Any]]:
        """The axes for `landscape --json`: per axis its label, its explained variance share
        (PCA) and its loading of every parameter ({name: 1} for a parameter axis)."""
        if self.axes is None or self.explained is None:
            return [{"label": name, "parameter": name, "loadings": {name: 1.0}} for name in self.names[:2]]
        return [{"label": f"PC {k + 1}", "explained": float(self.explained[k]),
                 "loadings": {n: float(v) for n, v in zip(self.names, self.axes[k])}} for k in range(2)]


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
    """Score a resolution x resolution grid over the design space (2 parameters) or over the
    PCA plane of all evaluated designs (more).

    evaluated: label -> designs [M, dim] (raw values) to project and mark; best: a design [dim].
    """
    if space.dim < 2:
        raise AdvisorError("a design-space map needs at least two design parameters")
    raw = {k: np.asarray(v, dtype=np.float64).reshape(-1, space.dim) for k, v in evaluated.items()}
    if space.dim == 2:  # the parameters as axes, over their whole bounds
        gx = np.linspace(space.low[0], space.high[0], resolution)
        gy = np.linspace(space.low[1], space.high[1], resolution)
        xx, yy = np.meshgrid(gx, gy)
        values = np.asarray(objective(np.stack([xx.reshape(-1), yy.reshape(-1)], axis=1))).reshape(xx.shape)
        return Landscape(title, list(space.names), None, None, None, gx, gy, values, np.ones(xx.shape, dtype=bool),
                         raw, np.asarray(best, dtype=np.float64))
    unit = {k: space.normalise(v) for k, v in raw.items()}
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
    return Landscape(title, list(space.names), mean, axes, explained, gx, gy, values, inside, coords, best_xy)


def plot_landscape(land: Landscape, path: str | Path) -> Path:
    """Write the map as a PNG (atomically, sgmorph.outputs.write_atomic); a PCA map has the
    table of its loadings beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pca = land.axes is not None
    if pca:
        fig, (ax, side) = plt.subplots(1, 2, figsize=(9.6, 6.4), dpi=120, gridspec_kw={"width_ratios": [4, 1]})
    else:
        fig, ax = plt.subplots(figsize=(7.0, 6.2), dpi=120)
    try:
        extent = (land.grid_x[0], land.grid_x[-1], land.grid_y[0], land.grid_y[-1])
        image = ax.imshow(land.values, origin="lower", extent=extent, aspect="auto", cmap="viridis")
        ax.contour(land.grid_x, land.grid_y, land.values, levels=8, colors="white", linewidths=0.5, alpha=0.6)
        if land.tie_level is not None and land.values.min() < land.tie_level < land.values.max():
            ax.contour(land.grid_x, land.grid_y, land.values, levels=[land.tie_level], colors="red",
                       linestyles="dashed", linewidths=1.2)
            ax.plot([], [], color="red", linestyle="dashed", label="within the twin gap of the best (inside)")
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
        x_label, y_label = land.labels
        ax.set_xlabel(x_label, fontsize=8 if pca else 10)
        ax.set_ylabel(y_label, fontsize=8 if pca else 10)
        ax.set_title(land.title, fontsize=10)
        # below the axes (inside, it could hide designs), on grey so that white and black markers show
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=4, fontsize=8, facecolor="0.6", edgecolor="none")
        if pca:
            _plot_loadings(side, land)
        fig.tight_layout()
    except BaseException:
        plt.close(fig)
        raise
    return save_figure(fig, path, dpi=120)


def _plot_loadings(ax: Any, land: Landscape) -> None:
    """The loadings as a table coloured by sign and size: rows parameters, columns PC 1 and PC 2."""
    table = np.asarray(land.axes).T  # [dim, 2]
    ax.imshow(table, cmap="coolwarm", vmin=-1, vmax=1, aspect="auto")
    for (i, k), value in np.ndenumerate(table):
        ax.text(k, i, f"{value:+.2f}", ha="center", va="center", fontsize=7)
    ax.set_xticks([0, 1], ["PC 1", "PC 2"], fontsize=8)
    ax.set_yticks(range(len(land.names)), land.names, fontsize=7)
    ax.xaxis.tick_top()
    ax.set_title("loadings\n(parameters in [-1, 1] units)", fontsize=8)

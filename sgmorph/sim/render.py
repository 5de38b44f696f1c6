"""PNG pictures of robots (G, ξ) in their start pose, from the env's camera (works headless)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from sgmorph.morphology import Morphology
from sgmorph.outputs import save_figure
from sgmorph.sim.camera import HEIGHT, WIDTH
from sgmorph.sim.env import MorphEnv


def render_design(morphology: Morphology, design: Sequence[float] | np.ndarray, path: str | Path) -> Path:
    """Save a PNG of the robot (G, ξ) in its start pose; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = MorphEnv(morphology, design, render_mode="rgb_array")
    try:
        env.reset(seed=0)
        image = env.render()
    finally:
        env.close()
    fig, ax = plt.subplots(figsize=(WIDTH / 100, HEIGHT / 100 + 0.5), dpi=100)
    ax.imshow(image)
    ax.set_axis_off()
    values = ", ".join(f"{v:.2f}" for v in env.design)
    ax.set_title(f"{morphology.family} / {morphology.id} ({morphology.dof} DoF)\ndesign [{values}]", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)

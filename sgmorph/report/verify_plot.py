"""The PNG of a `verify` check: every design's score against what it achieved, one marker per
arm (proposals and each source of controls), one colour per graph."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

MARKERS = {"proposal": ("*", 180), "uniform": ("o", 45), "near-data": ("^", 55), "best-stored": ("s", 50)}
"""Marker and size per arm: the proposals, then each source of controls."""
LABELS = {"proposal": "proposed", "uniform": "control: uniform over the design box",
          "near-data": "control: near a stored design", "best-stored": "control: best stored design"}


def _per_design(result: dict[str, Any]) -> dict[tuple[str, str, tuple[float, ...]], tuple[float | None, float]]:
    """(arm source, graph, design) -> (score, achieved: mean over seeds)."""
    achieved: dict[tuple[str, str, tuple[float, ...]], list[float]] = {}
    scores: dict[tuple[str, str, tuple[float, ...]], float | None] = {}
    for row in result["designs"]:
        source = "proposal" if row["arm"] == "proposed" else row.get("source", "uniform")
        key = (source, row["morphology"], tuple(row["design"]))
        achieved.setdefault(key, []).append(row["achieved"])
        scores[key] = row["score"]
    return {k: (scores[k], float(np.mean(v))) for k, v in achieved.items()}


def _title(result: dict[str, Any]) -> str:
    """The check's id and, per arm, the proposals' win rate with its by-proposal interval."""
    lines = []
    for source, arm in result["arms"].items():
        low, high = arm["win_rate_interval"]
        ci = "" if low is None or high is None else f", 95 % CI {low:.0%}–{high:.0%}"
        lines.append(f"vs {source}: won {arm['wins']:g} of {arm['pairs']} pairs ({arm['win_rate']:.0%}{ci})")
    return f"verify {result['verify_id']}\n" + "\n".join(lines)


def plot_verify(result: dict[str, Any], path: str | Path) -> Path:
    """PNG of every design's score against its achieved evaluation return (mean over seeds):
    proposals as stars, each source of controls its own marker, one colour per graph; without
    scores, achieved per graph. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from sgmorph.outputs import png_path, save_figure

    out = png_path(path)
    designs = _per_design(result)
    graphs = sorted({graph for _, graph, _ in designs})
    sources = [s for s in MARKERS if any(k[0] == s for k in designs)]  # the arms, in MARKERS' order
    offsets = dict(zip(sources, np.linspace(-0.2, 0.2, len(sources)))) if sources else {}
    colours = plt.get_cmap("tab10")
    scored = all(score is not None for score, _ in designs.values())
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    for (source, graph, _), (score, value) in designs.items():
        marker, size = MARKERS[source]
        x = score if scored else graphs.index(graph) + offsets.get(source, 0.0)
        ax.scatter([x], [value], marker=marker, s=size, color=colours(graphs.index(graph) % 10),
                   edgecolors="black", linewidths=0.6, zorder=3 if source == "proposal" else 2)
    handles = [Patch(color=colours(k % 10), label=g) for k, g in enumerate(graphs)]  # colour: graph
    handles += [ax.scatter([], [], marker=MARKERS[s][0], s=MARKERS[s][1], color="grey", edgecolors="black",
                           label=LABELS[s]) for s in sources]  # marker: arm
    if scored:
        ax.set_xlabel("score o(ξ, G) of the generalist")
    else:
        ax.set_xticks(range(len(graphs)), graphs)
        ax.set_xlabel("graph (designs not scored: no generalist)")
    b = result["budget"]
    ax.set_ylabel(f"achieved: evaluation return ({b['eval_episodes']} × {b['max_steps']} steps, mean over seeds)")
    ax.set_title(_title(result), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(handles=handles, fontsize=8, loc="best")
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)
    return out

"""`report`: the counterparts of the paper's Fig. 3 and Appendix figures for co-adaptation runs.

    write_report("out/repro", "docs/reproduction")

Files written: best_so_far_<env>.png (best design performance so far against designs built,
mean ± std over seeds per method), top3_<env>.png (mean performance of the top three
designs per run, as Fig. 3), per_morphology_<env>.png (best so far within each graph),
episodes_<env>_<method>.png (episodic returns with design switches marked, one panel per
seed), prospective_<env>_<method>.png (the advisor's score of each exploitation design when
it was chosen against the performance that design then achieved) and summary.md (tables,
prospective ρ, top-3 designs per method). A design's performance is its best episodic
return (sgmorph.measures.best_episodic_return); "method" is a curve of runs that differ
only in their seed (summary.group_runs).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from sgmorph.coadapt.plan import RUN_FILE
from sgmorph.coadapt.results import run_results
from sgmorph.errors import SgmorphError
from sgmorph.outputs import output_folder, save_figure, write_text_atomic
from sgmorph.report.summary import group_runs, prospective_pairs, summary_markdown

KIND_COLOURS = {"initial": "#dddddd", "exploit": "#cfe8cf", "explore": "#f6dcc4"}


class ReportError(SgmorphError):
    """Nothing to report: no run folders under --runs."""


def find_runs(runs: str | Path) -> list[Path]:
    """Run folders (those holding coadapt.json) under `runs`, sorted."""
    root = Path(runs)
    found = sorted(p.parent for p in root.glob(f"*/{RUN_FILE}")) if root.is_dir() else []
    if not found:
        raise ReportError(f"no co-adaptation runs under {root} (run `sgmorph coadapt --runs {root}` first)")
    return found


def best_so_far(cycles: Sequence[dict[str, Any]]) -> np.ndarray:
    """Best design performance among the first k designs built, k = 1..n."""
    return np.maximum.accumulate(np.array([c["best_return"] for c in cycles], dtype=np.float64))


def _mean_std(curves: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std over runs of curves of different lengths: at each x = 1..longest, over the
    runs that reached it."""
    n = max(len(c) for c in curves)
    table = np.full((len(curves), n), np.nan)
    for i, c in enumerate(curves):
        table[i, : len(c)] = c
    with warnings.catch_warnings():  # columns where no run has a value yet stay NaN (not drawn)
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.arange(1, n + 1), np.nanmean(table, axis=0), np.nanstd(table, axis=0)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_best_so_far(env: str, groups: dict[str, list[dict[str, Any]]], out: Path) -> Path:
    """Fig. 3-style curves: best-so-far performance against designs built per method."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for label, runs in sorted(groups.items()):
        x, mean, std = _mean_std([best_so_far(r["cycles"]) for r in runs if r["cycles"]])
        ax.plot(x, mean, label=f"{label} (n={len(runs)})")
        ax.fill_between(x, mean - std, mean + std, alpha=0.15)
    pool = next((sum(c["kind"] == "initial" for c in r["cycles"]) for rs in groups.values() for r in rs), 0)
    ax.axvline(pool + 0.5, color="grey", ls="--", lw=1, label="end of initial pool")
    ax.set(xlabel="designs built", ylabel="best episodic return so far", title=f"{env}: best design so far (mean ± std over seeds)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, out / f"best_so_far_{env}.png", dpi=110)


def top3(run: dict[str, Any]) -> float:
    """Mean performance of a run's three best designs (the statistic of the paper's Fig. 3)."""
    values = sorted((c["best_return"] for c in run["cycles"]), reverse=True)[:3]
    return float(np.mean(values)) if values else float("nan")


def plot_top3(env: str, groups: dict[str, list[dict[str, Any]]], out: Path) -> Path:
    """Fig. 3 counterpart: mean ± std over seeds of the top-3 designs' performance per method."""
    plt = _pyplot()
    labels = sorted(groups)
    values = [[top3(r) for r in groups[k]] for k in labels]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.bar(labels, [np.mean(v) for v in values], yerr=[np.std(v) for v in values], capsize=4, color="#7aa6c2")
    for i, v in enumerate(values):
        ax.scatter([i] * len(v), v, color="k", s=10, zorder=3)
    ax.set(ylabel="mean return of the top-3 designs", title=f"{env}: top-3 designs per run (mean ± std, dots = seeds)")
    ax.tick_params(axis="x", labelrotation=20)
    fig.tight_layout()
    return save_figure(fig, out / f"top3_{env}.png", dpi=110)


def plot_per_morphology(env: str, groups: dict[str, list[dict[str, Any]]], out: Path) -> Path:
    """Per graph: best-so-far performance among that graph's designs against designs built, per method."""
    plt = _pyplot()
    graphs = sorted({c["morphology"] for rs in groups.values() for r in rs for c in r["cycles"]})
    cols = min(4, len(graphs))
    rows = int(np.ceil(len(graphs) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows), squeeze=False, sharey=True)
    for ax, graph in zip(axes.flat, graphs):
        for label, runs in sorted(groups.items()):
            curves = []
            for r in runs:
                perf = np.array([c["best_return"] if c["morphology"] == graph else -np.inf for c in r["cycles"]])
                acc = np.maximum.accumulate(perf) if len(perf) else perf
                curves.append(np.where(np.isfinite(acc), acc, np.nan))
            if curves:
                x, mean, _ = _mean_std(curves)
                ax.plot(x, mean, label=label, lw=1.2)
        ax.set_title(graph, fontsize=9)
        ax.set_xlabel("designs built", fontsize=8)
        ax.xaxis.get_major_locator().set_params(integer=True)  # designs are counted
    for ax in list(axes.flat)[len(graphs):]:
        ax.axis("off")
    axes[0][0].set_ylabel("best return so far (graph)")
    axes[0][0].legend(fontsize=6)
    fig.suptitle(f"{env}: per-morphology best design so far (mean over seeds)", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, out / f"per_morphology_{env}.png", dpi=100)


def plot_episodes(env: str, label: str, runs: list[dict[str, Any]], out: Path) -> Path:
    """Episodic returns in collection order, one panel per seed; shaded spans mark each design
    (grey initial pool, green exploitation, orange exploration), labelled with the graph."""
    plt = _pyplot()
    runs = sorted(runs, key=lambda r: r["seed"])
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.2 * len(runs)), squeeze=False, sharex=True)
    for ax, run in zip(axes[:, 0], runs):
        start = 0
        for c in run["cycles"]:
            n = len(c["returns"])
            ax.axvspan(start - 0.5, start + n - 0.5, color=KIND_COLOURS[c["kind"]], lw=0)
            ax.axvline(start - 0.5, color="grey", lw=0.4)
            ax.plot(np.arange(start, start + n), c["returns"], color="k", lw=0.8)
            ax.text(start + n / 2 - 0.5, 1.0, c["morphology"], transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=6)
            start += n
        ax.set_ylabel(f"seed {run['seed']}", fontsize=8)
    axes[-1, 0].set_xlabel("episode (grey: initial pool, green: exploitation, orange: exploration)")
    fig.suptitle(f"{env} / {label}: episodic return, design switches marked", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, out / f"episodes_{env}_{label}.png", dpi=90)


def plot_prospective(env: str, label: str, runs: list[dict[str, Any]], out: Path) -> Path | None:
    """Scatter of predicted score at selection against achieved performance, one colour per
    graph; None for a method without exploitation designs (random)."""
    pairs = prospective_pairs(runs)
    if not pairs:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 4))
    for graph in sorted({p["morphology"] for p in pairs}):
        mine = [p for p in pairs if p["morphology"] == graph]
        ax.scatter([p["score"] for p in mine], [p["performance"] for p in mine], label=graph, s=22)
    ax.set(xlabel="score when chosen (each run's advisor on its own scale)", ylabel="performance achieved (best return)",
           title=f"{env} / {label}: exploitation designs, all seeds")
    ax.legend(fontsize=7, title="graph", title_fontsize=7)
    fig.tight_layout()
    return save_figure(fig, out / f"prospective_{env}_{label}.png", dpi=100)


def write_report(runs: str | Path, out: str | Path) -> dict[str, Any]:
    """Read every run under `runs`, write the PNGs and summary.md to `out`; return the file list
    and the per-run results (without per-episode returns)."""
    results = [run_results(p) for p in find_runs(runs)]  # before any file is made: a bad run writes nothing
    out = output_folder(out)
    files: list[Path] = []
    for env in sorted({r["env"] for r in results}):
        groups = group_runs([r for r in results if r["cycles"]], env)
        if not groups:
            continue
        files += [plot_best_so_far(env, groups, out), plot_top3(env, groups, out), plot_per_morphology(env, groups, out)]
        files += [plot_episodes(env, label, rs, out) for label, rs in sorted(groups.items())]
        files += [f for label, rs in sorted(groups.items()) if (f := plot_prospective(env, label, rs, out))]
    files.append(write_text_atomic(out / "summary.md", summary_markdown(results)))
    brief = [{k: v for k, v in r.items() if k != "cycles"} for r in results]
    return {"files": [str(f) for f in files], "runs": brief}

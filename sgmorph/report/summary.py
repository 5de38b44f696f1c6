"""The markdown summary of co-adaptation runs: per method the performance of the designs
found (best and top-3 mean, over seeds), exploitation against exploration, and the top-3
designs (paper, Fig. 3 and "Results")."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from sgmorph.design.calibration import MIN_DESIGNS_PER_GRAPH, rank_agreement
from sgmorph.design.stats import rank_correlation


def _ms(values: Sequence[float]) -> str:
    """'mean ± std' of a list (or '–')."""
    v = [x for x in values if x == x]
    return f"{np.mean(v):.3f} ± {np.std(v):.3f}" if v else "–"


def _top3_of(run: dict[str, Any]) -> float:
    values = sorted((c["best_return"] for c in run["cycles"]), reverse=True)[:3]
    return float(np.mean(values)) if values else float("nan")


def gain_over_pool(run: dict[str, Any]) -> float:
    """Best performance among the designs built after the initial pool minus the best of the pool."""
    pool = [c["best_return"] for c in run["cycles"] if c["kind"] == "initial"]
    later = [c["best_return"] for c in run["cycles"] if c["kind"] != "initial"]
    return max(later) - max(pool) if pool and later else float("nan")


def group_runs(results: Sequence[dict[str, Any]], env: str) -> dict[str, list[dict[str, Any]]]:
    """The runs of `env` by curve: runs that differ only in their seed. A curve is named by the
    method's label, plus the scale and/or precision where the runs of `env` differ in them
    (e.g. sgmorph-tiny and sgmorph-small), so that runs of other settings never average together."""
    runs = [r for r in results if r["env"] == env]
    varying = [key for key in ("scale", "precision") if len({r[key] for r in runs}) > 1]
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in runs:
        groups.setdefault("-".join([r["label"], *(str(r[key]) for key in varying)]), []).append(r)
    return groups


def prospective_pairs(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """(run, morphology, score when chosen, performance achieved) of every exploitation design built."""
    return [{"run": r["run_id"], "morphology": c["morphology"], "score": c["predicted_score"],
             "performance": c["best_return"]}
            for r in runs for c in r["cycles"]
            if c["kind"] == "exploit" and c.get("predicted_score") is not None and c["episodes"] >= c["planned_episodes"]]


def standardised_per_run(pairs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The pairs with score and performance standardised within each run (z-scores): every run
    has its own advisor, whose scores are on its own scale, and its own seed, whose designs do
    better or worse as a whole; only the order within a run says whether the advisor chose well."""
    def z(values: list[float]) -> np.ndarray:
        v = np.asarray(values, dtype=np.float64)
        # rounded, so that equal standings in two runs tie exactly
        return np.round((v - v.mean()) / v.std(), 9) if v.std() > 0 else np.zeros_like(v)

    out = []
    for run in sorted({p["run"] for p in pairs}):
        mine = [p for p in pairs if p["run"] == run]
        scores, perf = z([p["score"] for p in mine]), z([p["performance"] for p in mine])
        out += [{**p, "score": float(a), "performance": float(b)} for p, a, b in zip(mine, scores, perf)]
    return out


def prospective_rho(pairs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Prospective ρ of a method's pairs: the mean over runs of each run's own ρ, ρ of the pairs
    pooled with scores standardised per run (overall and within graphs), and ρ of the raw
    scores pooled."""
    runs = sorted({p["run"] for p in pairs})
    per_run = [rank_correlation([p["score"] for p in pairs if p["run"] == r],
                                [p["performance"] for p in pairs if p["run"] == r]) for r in runs]
    known = [v for v in per_run if v is not None]
    standard = rank_agreement(_as_achieved(standardised_per_run(pairs)), min_episodes=1)
    return {"designs": len(pairs), "per_run": float(np.mean(known)) if known else None, "runs": len(known),
            "pooled": standard.spearman, "within_graph": standard.spearman_within_graph,
            "graphs_within": standard.graphs_within,
            "pooled_raw": rank_agreement(_as_achieved(pairs), min_episodes=1).spearman}


def _as_achieved(pairs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Pairs with their performance (best episodic return) as the `achieved` of rank_agreement."""
    return [{**p, "achieved": p["performance"]} for p in pairs]


def paired_with_random(groups: dict[str, list[dict[str, Any]]]) -> list[str]:
    """Markdown lines: each method against the random method of the same seeds (every method of
    a seed starts from the same initial pool): best design, and the mean performance of its
    exploitation designs against that of random's designs after the pool."""
    random_runs = next((rs for label, rs in groups.items() if label.split("-")[0] == "random"), None)
    if random_runs is None:
        return []
    by_seed = {r["seed"]: r for r in random_runs}

    def after_pool(run: dict[str, Any], kind: str) -> float:
        return float(np.mean([c["best_return"] for c in run["cycles"] if c["kind"] == kind] or [np.nan]))

    lines = ["", "### Paired by seed with the random method", "",
             "On the seeds both ran: the method's best design against random's (mean over the seeds, the "
             "relative difference of the means, seeds where the method is higher), and the mean performance "
             "of the method's exploitation designs − that of random's designs after the pool.", "",
             "| method | seeds | best design | random's best | difference | higher | exploitation − random designs | higher |",
             "|---|---|---|---|---|---|---|---|"]
    for label, rs in sorted(groups.items()):
        pairs = [(r, by_seed[r["seed"]]) for r in rs if r["seed"] in by_seed and r is not by_seed[r["seed"]]]
        pairs = [(r, q) for r, q in pairs if r["best"] and q["best"]]
        if not pairs:
            continue
        best = np.array([r["best"]["best_return"] for r, _ in pairs])
        base = np.array([q["best"]["best_return"] for _, q in pairs])
        relative = f"{best.mean() / base.mean() - 1:+.1%}" if base.mean() > 0 else "–"
        gain = [after_pool(r, "exploit") - after_pool(q, "explore") for r, q in pairs]
        finite = [g for g in gain if np.isfinite(g)]
        lines.append(f"| {label} | {len(pairs)} | {best.mean():.3f} | {base.mean():.3f} | {relative} | "
                     f"{int((best > base).sum())}/{len(pairs)} | "
                     + (f"{np.mean(finite):+.3f} | {sum(g > 0 for g in finite)}/{len(finite)} |" if finite else "– | – |"))
    return lines


def _rho(value: float | None) -> str:
    return "–" if value is None else f"{value:+.2f}"


def summary_markdown(results: Sequence[dict[str, Any]]) -> str:
    """summary.md: one section per family."""
    lines = ["# Co-adaptation report", "",
             "A design's performance is its best episodic return. Mean ± std over the seeds of each method.", ""]
    for env in sorted({r["env"] for r in results}):
        groups = group_runs(results, env)
        lines += [f"## {env}", "",
                  "| method | runs (seeds) | designs built | episodes | best design | top-3 designs | "
                  "mean perf. of exploitation designs | mean perf. of exploration designs | "
                  "best after the pool − best of the pool | best design found in (initial/exploit/explore) |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for label, rs in sorted(groups.items()):
            exploit = [np.mean([c["best_return"] for c in r["cycles"] if c["kind"] == "exploit"] or [np.nan]) for r in rs]
            explore = [np.mean([c["best_return"] for c in r["cycles"] if c["kind"] == "explore"] or [np.nan]) for r in rs]
            found = [r["best"]["kind"] for r in rs if r["best"]]
            where = "/".join(str(found.count(k)) for k in ("initial", "exploit", "explore"))
            seeds = ",".join(str(r["seed"]) for r in sorted(rs, key=lambda r: r["seed"]))
            built = "/".join(str(r["designs_built"]) for r in rs) + f" of {rs[0]['planned_cycles']}"
            lines.append(
                f"| {label} | {len(rs)} ({seeds}) | {built} | {sum(r['episodes'] for r in rs)} | "
                f"{_ms([r['best']['best_return'] for r in rs if r['best']])} | {_ms([_top3_of(r) for r in rs])} | "
                f"{_ms(exploit)} | {_ms(explore)} | {_ms([gain_over_pool(r) for r in rs])} | {where} |")
        lines += paired_with_random(groups)
        lines += ["", "### Prospective calibration", "",
                  "Spearman ρ between the advisor's score of each exploitation design when it was chosen and "
                  "the performance the design then achieved. Each run has its own advisor, whose scores are on "
                  "its own scale, and each seed does better or worse as a whole: *per run* is the mean over runs of "
                  "each run's ρ; *pooled* ranks all the method's designs with score and performance standardised "
                  "within each run, overall and within graphs "
                  f"(the mean over graphs with {MIN_DESIGNS_PER_GRAPH}+ such designs); *raw* pools the scores as "
                  "recorded.", "",
                  "| method | exploitation designs | ρ per run (runs) | ρ pooled | ρ within graphs (graphs) | ρ raw | "
                  "choices per graph |",
                  "|---|---|---|---|---|---|---|"]
        for label, rs in sorted(groups.items()):
            pairs = prospective_pairs(rs)
            if not pairs:
                continue
            rho = prospective_rho(pairs)
            graphs = sorted({p["morphology"] for p in pairs})
            counts = ", ".join(f"{g} {sum(p['morphology'] == g for p in pairs)}" for g in graphs)
            lines.append(f"| {label} | {rho['designs']} | {_rho(rho['per_run'])} ({rho['runs']}) | {_rho(rho['pooled'])} | "
                         f"{_rho(rho['within_graph'])} ({rho['graphs_within']}) | {_rho(rho['pooled_raw'])} | {counts} |")
        lines += ["", "### Top-3 designs per method (over all its seeds)", ""]
        for label, rs in sorted(groups.items()):
            designs = sorted(((c, r) for r in rs for c in r["cycles"]), key=lambda cr: -cr[0]["best_return"])[:3]
            lines += [f"**{label}**", "", "| rank | graph | design | best return | mean return | cycle (kind) | seed |",
                      "|---|---|---|---|---|---|---|"]
            for k, (c, r) in enumerate(designs, start=1):
                design = ", ".join(f"{v:.3f}" for v in c["design"])
                lines.append(f"| {k} | {c['morphology']} | {design} | {c['best_return']:.3f} | "
                             f"{c['mean_return']:.3f} | {c['cycle']} ({c['kind']}) | {r['seed']} |")
            lines.append("")
    return "\n".join(lines) + "\n"

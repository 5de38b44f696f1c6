"""What a co-adaptation run found, read from its store: per cycle the design built, its
episodic returns in order, and its performance: the paper's best episodic return
(sgmorph.measures.best_episodic_return, as its GNN-predictor dataset and Fig. 3 use it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import json

from sgmorph.coadapt.plan import (
    EPISODE_STRIDE, RUN_DEVICES, RUN_FILE, RunError, RunSpec, cycle_at, cycle_of_seed, num_cycles, read_run_file,
    recorded_choices,
)
from sgmorph.measures import best_episodic_return
from sgmorph.errors import UnknownMorphologyError
from sgmorph.morphology import find_family
from sgmorph.outputs import write_text_atomic
from sgmorph.store import Store


def load_spec(root: str | Path) -> RunSpec:
    """The RunSpec of a run folder (from its coadapt.json), with its family as the run's store
    knows it (a family from a file is known there once an episode is stored)."""
    path = Path(root) / RUN_FILE
    data = read_run_file(path)
    try:
        try:
            family = find_family(str(data["env"]), Store(root))
        except UnknownMorphologyError:
            raise RunError(f"{path}: family {data['env']!r} is unknown here, and the run's store holds none of "
                           "its episodes yet") from None
        return RunSpec.from_dict(data, family)
    except (KeyError, TypeError, ValueError) as exc:
        raise RunError(f"{path}: not the settings of a co-adaptation run ({type(exc).__name__}: {exc})") from None


def record_device(root: str | Path, name: str) -> None:
    """Add the device `name` (sgmorph.nn.device.describe_device) to the devices coadapt.json lists
    (in first-use order), unless it is there."""
    path = Path(root) / RUN_FILE
    data = read_run_file(path)
    if name not in data.get(RUN_DEVICES, []):
        data[RUN_DEVICES] = [*data.get(RUN_DEVICES, []), name]
        write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True))


def run_results(root: str | Path) -> dict[str, Any]:
    """{"run_id", "label", "env", "method", "seed", "scale", "precision", "devices", "cycles": [...],
    "designs_built", "episodes", "best": the cycle with the best design} of one run folder."""
    spec = load_spec(root)
    devices = read_run_file(Path(root) / RUN_FILE).get(RUN_DEVICES, [])
    store = Store(root)
    rows = store.query('SELECT seed, morphology, design_id, design, "return" FROM episodes '
                       "WHERE seed IS NOT NULL ORDER BY seed")
    # the advisor's score of each exploitation design when it was chosen (prospective calibration)
    chosen = {cycle: float(row["score"]) for cycle, row in recorded_choices(store, spec.run_id).items()}
    per_cycle: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        per_cycle.setdefault(cycle_of_seed(int(r["seed"])), []).append(r)
    cycles = []
    for i in range(num_cycles(spec)):
        eps = per_cycle.get(i, [])
        if not eps:
            break
        returns = [float(e["return"]) for e in eps]
        cycles.append({
            "cycle": i, "kind": cycle_at(spec, i).kind, "morphology": eps[0]["morphology"],
            "design_id": eps[0]["design_id"], "design": [float(v) for v in eps[0]["design"]],
            "episodes": len(eps), "planned_episodes": cycle_at(spec, i).episodes,
            "best_return": best_episodic_return(returns), "mean_return": sum(returns) / len(returns), "returns": returns,
            "episode_index": [int(e["seed"]) % EPISODE_STRIDE for e in eps],
            "predicted_score": chosen.get(i),
        })
    built = [c for c in cycles if c["episodes"] >= c["planned_episodes"]]
    best = max(cycles, key=lambda c: c["best_return"]) if cycles else None
    return {"run_id": spec.run_id, "label": spec.label, "env": spec.env, "method": spec.method,
            "seed": spec.seed, "scale": spec.scale_tag, "precision": spec.precision, "devices": devices,
            "planned_cycles": num_cycles(spec),
            "designs_built": len(built), "episodes": sum(c["episodes"] for c in cycles),
            "cycles": cycles, "best": None if best is None else {k: v for k, v in best.items() if k not in ("returns", "episode_index")}}

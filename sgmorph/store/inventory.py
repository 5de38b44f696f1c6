"""`store models` and `store proposals`: what a store's registry and proposal sets hold, one
row each, without writing SQL (docs/store.md, "Models and proposals")."""

from __future__ import annotations

import json
from typing import Any

from sgmorph.store.store import Store


def _json(text: Any) -> dict[str, Any]:
    try:
        value = json.loads(text or "{}")
    except (TypeError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def _checkpoint_meta(store: Store, path: str) -> dict[str, Any]:
    """The model.json of a checkpoint folder ({} where there is none)."""
    meta = store.root / path / "model.json"
    if not meta.is_file():
        return {}
    try:
        return _json(meta.read_text(encoding="utf-8"))
    except OSError:
        return {}


def model_rows(store: Store) -> list[dict[str, Any]]:
    """One dict per registered model, oldest first: model_id, kind, family, morphology, parent,
    iterations (this training's), iterations_total, interrupted, device, created_at, path.
    Fields the registry row lacks are read from the checkpoint's model.json."""
    out = []
    for row in store.models():
        extra = _json(row.get("extra"))
        meta = _checkpoint_meta(store, str(row["path"]))

        def get(key: str) -> Any:
            return extra[key] if key in extra else meta.get(key)

        out.append({
            "model_id": row["model_id"], "kind": row["kind"], "family": row.get("family"),
            "morphology": row.get("morphology"), "parent": get("parent"), "iterations": get("iterations"),
            "iterations_total": get("iterations_total"), "interrupted": bool(get("interrupted")),
            "device": get("device"), "created_at": row["created_at"], "path": row["path"],
        })
    return out


def proposal_sets(store: Store) -> list[dict[str, Any]]:
    """One dict per proposal set, oldest first: proposal_set, model_id, family, designs (rows),
    graphs, best_score, worst_score, selected ("morphology rank k", where one was selected),
    created_at."""
    rows = store.query("SELECT proposal_set, model_id, family, morphology, rank, score, extra, created_at "
                       "FROM proposals ORDER BY created_at, proposal_set, rank")
    sets: dict[str, dict[str, Any]] = {}
    for row in rows:
        entry = sets.setdefault(row["proposal_set"], {
            "proposal_set": row["proposal_set"], "model_id": row["model_id"], "family": row["family"],
            "designs": 0, "graphs": [], "best_score": None, "worst_score": None, "selected": None,
            "created_at": row["created_at"]})
        entry["designs"] += 1
        if row["morphology"] not in entry["graphs"]:
            entry["graphs"].append(row["morphology"])
        score = float(row["score"])
        entry["best_score"] = score if entry["best_score"] is None else max(entry["best_score"], score)
        entry["worst_score"] = score if entry["worst_score"] is None else min(entry["worst_score"], score)
        if _json(row["extra"]).get("selected"):
            entry["selected"] = f"{row['morphology']} rank {row['rank']}"
    return list(sets.values())

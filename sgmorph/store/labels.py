"""Labels: evaluated designs, a view over the episodes the store already holds (docs/store.md
"Labels").

A label is one design of one graph measured under one training budget: its evaluation return
(sgmorph.measures: the mean return of its deterministic evaluation episodes), the number of
those episodes, the budget its controller was trained with (the evaluation episodes'
`provenance.budget`: verify records {episodes, updates, max_steps, eval_episodes}, `collect
--policy specialist --purpose evaluation` what the stored specialist's model.json says, null
where nothing is known) and the episodes' sources. A design measured under two budgets has
two labels. Nothing is copied: `labels` is a DuckDB view beside the five tables, so `store
query "SELECT * FROM labels"` reads it, and evaluation episodes merged into the store (`store
merge`, `verify --keep`) become labels with them.

Training episodes can stand in for labels (`training_labels`): a design without evaluation
episodes is labelled with the best return of its training episodes (the paper's best
episodic return), flagged `kind = "training"`, with the number of training episodes as its
budget. That is off by default (sgmorph.config.DEFAULT_TRAINING_LABELS): a noisy training
episode is not the deterministic measurement of an evaluation.
"""

from __future__ import annotations

import json
from typing import Any, Sequence

from sgmorph.measures import evaluation_return
from sgmorph.store.provenance import EVALUATION, PURPOSE_SQL

LABEL_KINDS = ("evaluation", "training")
"""What a label's value is: an evaluation return, or the best return of training episodes."""

LABELS_SQL = (
    "SELECT family, morphology, design_id, any_value(design) AS design, "
    "json_extract_string(provenance, '$.budget') AS budget, avg(\"return\") AS evaluation_return, "
    "count(*) AS evaluations, list(\"return\" ORDER BY episode_id) AS returns, "
    "list(DISTINCT source ORDER BY source) AS sources FROM episodes "
    f"WHERE {PURPOSE_SQL} = '{EVALUATION}' GROUP BY family, morphology, design_id, budget"
)
"""The `labels` view: one row per (family, morphology, design, budget) with evaluation episodes;
evaluation_return is sgmorph.measures.evaluation_return of `returns` (their mean)."""


def label_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows of the labels view as the advisor reads them: budget parsed from its JSON, the
    evaluation return recomputed by its one definition, kind "evaluation"."""
    out = []
    for r in rows:
        budget = json.loads(r["budget"]) if r.get("budget") else None
        out.append({"family": r["family"], "morphology": r["morphology"], "design_id": r["design_id"],
                    "design": [float(v) for v in r["design"]], "budget": budget,
                    "evaluation_return": evaluation_return(r["returns"]), "evaluations": int(r["evaluations"]),
                    "sources": list(r["sources"]), "kind": "evaluation"})
    return out


def training_labels(designs: Sequence[dict[str, Any]], labelled: set[str]) -> list[dict[str, Any]]:
    """Labels from training episodes for the designs (rows of Store.designs, whose best_return is
    the paper's best episodic return of its training episodes) not in `labelled` (design ids
    with evaluation labels), kind "training", their training episodes as the budget."""
    return [{"family": d["family"], "morphology": d["morphology"], "design_id": d["design_id"],
             "design": [float(v) for v in d["design"]], "budget": {"episodes": d["episodes"] - d["evaluations"]},
             "evaluation_return": float(d["best_return"]), "evaluations": 0, "sources": list(d["sources"]),
             "kind": "training"}
            for d in designs if d["design_id"] not in labelled and d["best_return"] is not None]

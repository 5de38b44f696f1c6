"""The generalist that scores designs: a registered checkpoint of kind "generalist" in the
store (sgmorph.rl.models), the latest of the family unless a model id is given."""

from __future__ import annotations

from typing import Any

from sgmorph.errors import AdvisorError
from sgmorph.rl.models import find_model


def find_generalist(store: Any, family: str | None, model_id: str | None) -> dict[str, Any]:
    """The models row of `model_id`, else of the latest generalist of `family` (of any family
    when family is None)."""
    if family is None and model_id is None:
        rows = [r for r in store.models() if r["kind"] == "generalist"]
        if not rows:
            raise AdvisorError(
                f"the store {store.root} has no generalist: train one first (sgmorph train-generalist)"
            )
        return rows[-1]
    record = find_model(store, "generalist", family or "", model_id)
    if record["kind"] != "generalist":
        raise AdvisorError(f"model {model_id!r} is a {record['kind']}, not a generalist")
    if family is not None and record["family"] != family:
        raise AdvisorError(f"model {model_id!r} is a generalist of {record['family']}, not of {family}")
    return record

"""The experience store: schemas, atomic Parquet writer, DuckDB catalog, replay loading.

See docs/store.md for the layout and the commit protocol.
"""

from typing import Any

from sgmorph.store.episode import Episode
from sgmorph.store.maintenance import Report, compact, validate
from sgmorph.store.provenance import PURPOSES
from sgmorph.store.store import Store

__all__ = ["PURPOSES", "Episode", "Report", "Store", "Transitions", "compact", "validate"]


def __getattr__(name: str) -> Any:
    """Transitions live with torch, which is imported only when first asked for."""
    if name == "Transitions":
        from sgmorph.store.loading import Transitions

        return Transitions
    raise AttributeError(f"module 'sgmorph.store' has no attribute {name!r}")

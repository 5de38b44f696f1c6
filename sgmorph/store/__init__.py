"""The experience store: schemas, atomic Parquet writer, DuckDB catalog, replay loading.

See docs/store.md for the layout and the commit protocol.
"""

from typing import Any

from sgmorph.store.episode import Episode
from sgmorph.store.maintenance import Report, compact, validate
from sgmorph.store.store import Store

__all__ = ["Episode", "Replay", "Report", "Store", "Transitions", "compact", "validate"]


def __getattr__(name: str) -> Any:
    """Replay and Transitions live with torch, which is imported only when first asked for."""
    if name in ("Replay", "Transitions"):
        from sgmorph.store import loading

        return getattr(loading, name)
    raise AttributeError(f"module 'sgmorph.store' has no attribute {name!r}")

"""The experience store: schemas, atomic Parquet writer, DuckDB catalog, replay loading.

See docs/store.md for the layout and the commit protocol.
"""

from sgmorph.store.episode import Episode
from sgmorph.store.loading import Replay, Transitions
from sgmorph.store.maintenance import Report, compact, validate
from sgmorph.store.store import Store

__all__ = ["Episode", "Replay", "Report", "Store", "Transitions", "compact", "validate"]

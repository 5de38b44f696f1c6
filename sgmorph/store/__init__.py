"""The experience store: schemas, atomic Parquet writer, DuckDB catalog, replay loading.

See docs/store.md for the layout and the commit protocol. Its names are imported when first
asked for (sgmorph.lazy): DuckDB, pyarrow and numpy with Store, torch with Transitions.
"""

from sgmorph.lazy import lazy_exports

__all__ = ["PURPOSES", "Episode", "Report", "Store", "Transitions", "compact", "validate"]

__getattr__ = lazy_exports(__name__, {"Episode": "episode", "Report": "maintenance", "compact": "maintenance",
                                      "validate": "maintenance", "PURPOSES": "provenance", "Store": "store",
                                      "Transitions": "loading"})

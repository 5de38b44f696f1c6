"""Importers for lab recordings (ROS 2 bags, MCAP, CSV, Parquet, HDF5), all writing through store/.

    from sgmorph.ingest import import_recording
    report = import_recording("run.mcap", "mapping.yaml", Store(root), dry_run=True)

Its names are imported when first asked for (sgmorph.lazy), so that the CLI reads FORMATS
(sgmorph.ingest.formats) without h5py, pyarrow and the store.
"""

from sgmorph.lazy import lazy_exports

__all__ = ["FORMATS", "ImportReport", "Mapping", "import_recording", "load_mapping", "read_episodes"]

__getattr__ = lazy_exports(__name__, {"FORMATS": "formats", "ImportReport": "importer",
                                      "import_recording": "importer", "read_episodes": "importer",
                                      "Mapping": "mapping", "load_mapping": "mapping"})

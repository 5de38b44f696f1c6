"""Importers for lab recordings (ROS 2 bags, MCAP, CSV, Parquet, HDF5), all writing through store/.

    from sgmorph.ingest import import_recording
    report = import_recording("run.mcap", "mapping.yaml", Store(root), dry_run=True)
"""

from sgmorph.ingest.importer import FORMATS, ImportReport, import_recording, read_episodes
from sgmorph.ingest.mapping import Mapping, load_mapping

__all__ = ["FORMATS", "ImportReport", "Mapping", "import_recording", "load_mapping", "read_episodes"]

"""The recording formats `sgmorph import` reads (docs/importing.md), without their readers."""

FORMATS = ("rosbag2", "mcap", "csv", "parquet", "hdf5")

"""sgmorph: an offline-first data pipeline and design advisor for robot co-design (SG-MOrph)."""

__version__ = "0.1.0"

import sgmorph.sim  # noqa: E402  registers the shipped families with gymnasium (sgmorph.sim.registration)

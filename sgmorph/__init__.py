"""sgmorph: an offline-first data pipeline and design advisor for robot co-design (SG-MOrph)."""

__version__ = "0.1.0"

from sgmorph.gymnasium_envs import register_with_gymnasium  # noqa: E402

register_with_gymnasium()  # sgmorph/<family>-v0 for gymnasium.make, once gymnasium is imported

"""Co-adaptation (Algorithm 1 of the paper) and its baselines, resumable from the store."""

from typing import Any

from sgmorph.coadapt.plan import METHODS, RunError, RunSpec
from sgmorph.coadapt.results import load_spec, run_results
from sgmorph.coadapt.scales import SCALES, Scale, ScaleError, make_scale

__all__ = ["METHODS", "SCALES", "RunError", "RunSpec", "Scale", "ScaleError", "coadapt", "learning_config",
           "load_spec", "make_scale", "run_results"]


def __getattr__(name: str) -> Any:
    """coadapt and learning_config live with torch, which is imported only when first asked for
    (the CLI builds its options from Scale at every start)."""
    if name in ("coadapt", "learning_config"):
        from sgmorph.coadapt import loop

        return getattr(loop, name)
    raise AttributeError(f"module 'sgmorph.coadapt' has no attribute {name!r}")

"""Co-adaptation (Algorithm 1 of the paper) and its baselines, resumable from the store."""

from sgmorph.coadapt.loop import coadapt, learning_config
from sgmorph.coadapt.plan import METHODS, RunError, RunSpec
from sgmorph.coadapt.results import load_spec, run_results
from sgmorph.coadapt.scales import SCALES, Scale, ScaleError, make_scale

__all__ = ["METHODS", "SCALES", "RunError", "RunSpec", "Scale", "ScaleError", "coadapt", "learning_config",
           "load_spec", "make_scale", "run_results"]

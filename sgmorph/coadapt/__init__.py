"""Co-adaptation (Algorithm 1 of the paper) and its baselines, resumable from the store.

Its names are imported when first asked for (sgmorph.lazy): the CLI builds its options from
Scale at every start without the store, and coadapt and learning_config bring torch.
"""

from sgmorph.lazy import lazy_exports

__all__ = ["METHODS", "SCALES", "RunError", "RunSpec", "Scale", "ScaleError", "coadapt", "learning_config",
           "load_spec", "make_scale", "run_results"]

__getattr__ = lazy_exports(__name__, {"METHODS": "plan", "RunError": "plan", "RunSpec": "plan",
                                      "load_spec": "results", "run_results": "results", "SCALES": "scales",
                                      "Scale": "scales", "ScaleError": "scales", "make_scale": "scales",
                                      "coadapt": "loop", "learning_config": "loop"})

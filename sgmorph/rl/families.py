"""`train-generalist` over a store: the generalist of one family, or of every family the store
holds, each new or continuing the family's newest generalist with that generalist's config."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import torch

from sgmorph.config import LearningConfig, load_config
from sgmorph.interrupts import explain
from sgmorph.morphology import find_family
from sgmorph.nn.device import CPU
from sgmorph.rl.training import NoDataError, planned_updates, resumed_config, train_generalist
from sgmorph.store import Store

FamilyProgress = Callable[[str, int, int, dict[str, float]], None]
"""progress(family, updates done, updates in all, latest losses) after every update."""


def run_config(
    store: Store, family: str, config_file: str | Path | None = None, overrides: Iterable[str] = (),
    resume: bool = False,
) -> LearningConfig:
    """The config of one family's run: the paper's defaults, or with `resume` the config of the
    family's newest generalist, then the config file and the overrides (load_config)."""
    return load_config(config_file, overrides, resumed_config(store, family) if resume else None)


def train_generalists(
    store: Store,
    family: str | None = None,
    config_file: str | Path | None = None,
    overrides: Sequence[str] = (),
    iterations: int | None = None,
    resume: bool = False,
    morphology_ids: Sequence[str] | None = None,
    seed: int | None = None,
    progress: FamilyProgress | None = None,
    device: torch.device = CPU,
    include_evaluation: bool = False,
) -> list[dict[str, Any]]:
    """train_generalist for `family`, else for every family in the store (in name order), each
    with its run_config, on `device`, on the training episodes (and the evaluation ones with
    `include_evaluation`); one result dict per family. NoDataError if the store holds no episodes."""
    resolved = find_family(family, store) if family else None  # a path names its family once, here
    families = [resolved.name] if resolved is not None else sorted({r["family"] for r in store.morphologies()})
    if not families:
        raise NoDataError(f"the store {store.root} holds no episodes; run `sgmorph collect` first")
    results = []
    for name in families:
        config = run_config(store, name, config_file, overrides, resume)
        total = planned_updates(store, name, config, iterations, resume)

        def show(it: int, metrics: dict[str, float], name: str = name, total: int = total) -> None:
            progress(name, it, total, metrics)  # type: ignore[misc]  # only passed when given

        try:
            results.append(train_generalist(store, resolved or name, config, total, resume, morphology_ids, seed,
                                            show if progress is not None else None, device, include_evaluation))
        except KeyboardInterrupt as exc:
            if not results:
                raise
            finished = ", ".join(f"{r['family']} ({r['model_id']})" for r in results)
            raise explain(exc, f"the generalists trained before are saved: {finished}") from None
    return results

"""The specialist as a `collect` policy: acts with the MLP SAC actor and trains online after
every episode (`--train-iters` updates; paper: 1,000), optionally warm-started by distillation;
saved and registered after collect (`save_collected`), and run again, without training, as
`collect --policy specialist --model ID` and verify's evaluation episodes (`TrainedSpecialistPolicy`)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from sgmorph.config import LearningConfig
from sgmorph.morphology import Morphology, design_id
from sgmorph.morphology.task import observation_size
from sgmorph.nn.device import CPU, generator_on
from sgmorph.rl.replay import ReplayBuffer, flat_obs
from sgmorph.rl.sac import Specialist
from sgmorph.nn.checkpoint import CheckpointError, load_meta
from sgmorph.rl.distill import ProgressFn
from sgmorph.rl.models import find_model, load_specialist, model_folder, save_model
from sgmorph.rl.training import distill_specialist
from sgmorph.rl.updates import to_floats
from sgmorph.store import Episode, Store


class SpecialistPolicy:
    """`act(obs)` with the specialist; `observe(episode)` adds the episode to its replay and trains."""

    name = "sac"

    def __init__(self, specialist: Specialist, train_iters: int, seed: int | None = None) -> None:
        self.specialist = specialist
        self.train_iters = train_iters
        self.device = specialist.device
        self.replay = ReplayBuffer(specialist.obs_dim, specialist.action_dim, specialist.config.replay_size, self.device)
        self.generator = generator_on(self.device, seed)
        self.started_from: str | None = None  # the distilled specialist's model id (--from-generalist)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """A sampled (or mean) action [N] in [-1, 1] for a flat observation [5 + 2N]."""
        x = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0).to(self.device)
        return self.specialist.act(x, deterministic)[0].cpu().numpy()

    def add(self, obs_global: torch.Tensor, obs_nodes: torch.Tensor, action: torch.Tensor, reward: torch.Tensor,
            next_obs_global: torch.Tensor, next_obs_nodes: torch.Tensor, terminated: torch.Tensor) -> None:
        """Append transitions (the store's split observations) to the replay."""
        self.replay.add(flat_obs(obs_global, obs_nodes), action, reward,
                        flat_obs(next_obs_global, next_obs_nodes), terminated.float())

    def observe(self, episode: Episode) -> dict[str, float] | None:
        """Add the episode, then run `train_iters` SAC updates; return the last losses."""
        t = {k: torch.as_tensor(np.asarray(getattr(episode, k))) for k in
             ("obs_global", "obs_nodes", "action", "reward", "next_obs_global", "next_obs_nodes", "terminated")}
        self.add(**{k: v.float() if k != "terminated" else v for k, v in t.items()})
        return self.train(self.train_iters)

    def train(self, updates: int) -> dict[str, float] | None:
        """`updates` SAC updates on random replay batches; the last losses (None for 0 updates),
        read from the device once, after the loop."""
        metrics = None
        for _ in range(updates):
            metrics = self.specialist.update(self.replay.sample(self.specialist.config.batch_size, self.generator))
        return None if metrics is None else to_floats(metrics)


class TrainedSpecialistPolicy:
    """A trained specialist acting without training: a saved one (`collect --policy specialist
    --model ID`, `model_id` its id) or one just trained (verify's evaluation, no id). The mean
    action with `deterministic`, else a sample (torch's global generator, seeded by collect)."""

    name = "specialist"

    def __init__(self, specialist: Specialist, model_id: str | None, deterministic: bool) -> None:
        self.specialist, self.model_id, self.deterministic = specialist, model_id, deterministic
        self.provenance = {**({} if model_id is None else {"model": model_id}), "deterministic": deterministic}

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """An action [N] in [-1, 1] for a flat observation [5 + 2N]."""
        x = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0).to(self.specialist.device)
        return self.specialist.act(x, self.deterministic or deterministic)[0].cpu().numpy()

    def observe(self, episode: Episode) -> dict[str, float] | None:
        return None


def stored_specialist_policy(store: Store, morphology: Morphology, model_id: str, deterministic: bool,
                             seed: int | None = None) -> TrainedSpecialistPolicy:
    """The policy of `collect --policy specialist --model ID`; CheckpointError unless the model is a
    specialist of this family and morphology (its observations and actions have their sizes)."""
    record = specialist_record(store, model_id)
    if (record["family"], record["morphology"]) != (morphology.family, morphology.id):
        raise CheckpointError(f"model {model_id} is a specialist of {record['family']}/{record['morphology']}, "
                              f"not of {morphology.family}/{morphology.id}")
    if seed is not None:
        torch.manual_seed(seed)
    specialist, meta = load_specialist(model_folder(store, record))
    specialist.actor.eval()
    policy = TrainedSpecialistPolicy(specialist, model_id, deterministic)
    policy.provenance["budget"] = training_budget(meta)  # what its evaluation episodes are a label of
    return policy


def training_budget(meta: dict[str, Any]) -> dict[str, Any] | None:
    """How a stored specialist was trained, from its model.json: {episodes, updates} (updates after
    each episode) for one `collect --policy sac --save` trained, {"distilled_from": generalist}
    for one `distill` made, None where the file does not say."""
    if meta.get("trained_by") == "collect":
        return {"episodes": len(meta.get("collected") or []), "updates": meta.get("train_iters")}
    if meta.get("generalist") is not None:
        return {"distilled_from": meta["generalist"]}
    return None


def specialist_record(store: Store, model_id: str) -> dict[str, Any]:
    """The registry record of the specialist `model_id`; CheckpointError if there is none or it
    is another kind of model."""
    record = find_model(store, "specialist", "", model_id=model_id)
    if record["kind"] != "specialist":
        raise CheckpointError(f"model {model_id} is a {record['kind']}, not a specialist "
                              "(sgmorph distill or collect --policy sac make specialists)")
    return record


def stored_design(store: Store, model_id: str) -> list[float]:
    """The design a stored specialist was trained for (the default design of `--policy specialist`)."""
    record = specialist_record(store, model_id)
    return [float(v) for v in load_meta(model_folder(store, record))["design"]]


def save_collected(store: Store, policy: SpecialistPolicy, morphology: Morphology, design: np.ndarray,
                   config: LearningConfig, result: dict[str, Any], seed: int | None) -> str:
    """Save and register the specialist `collect --policy sac` trained; return its model id.

    Its model.json names the episodes it was trained on (`collected`) and the distilled
    specialist it started from, if any."""
    meta = {"family": morphology.family, "morphology": morphology.id, "morphologies": [morphology.id],
            "design": [float(v) for v in design], "design_id": design_id(design),
            "trained_by": "collect", "collected": result["episode_ids"], "train_iters": policy.train_iters,
            "started_from": policy.started_from, "seed": seed}
    metrics = {"mean_return": result["mean_return"], "best_return": result["best_return"]}
    return save_model(store, "specialist", policy.specialist, meta, config,
                      {k: float(v) for k, v in metrics.items() if v is not None})


def _distilled(store: Store, morphology: Morphology, design: np.ndarray, config: LearningConfig,
               seed: int | None, progress: ProgressFn | None, device: torch.device = CPU) -> tuple[Specialist, str]:
    """The newest specialist distilled for this (G, ξ) (by `sgmorph distill`; not one a collect
    trained), else distil one now (`config.distill.iterations` updates, reported to `progress`)
    and register it; with its model id."""
    did = design_id(design)
    rows = [r for r in store.models() if r["kind"] == "specialist" and r["family"] == morphology.family
            and r["morphology"] == morphology.id and r["design_id"] == did]
    distilled = [r for r in rows if "generalist" in load_meta(model_folder(store, r))]
    if distilled:
        record = distilled[-1]
    else:
        model_id = distill_specialist(store, morphology, design, config, seed=seed, progress=progress,
                                      device=device)["model_id"]
        record = find_model(store, "specialist", morphology.family, model_id=model_id)
    return load_specialist(model_folder(store, record), device)[0], record["model_id"]


def specialist_policy(
    store: Store,
    morphology: Morphology,
    design: np.ndarray,
    config: LearningConfig | None = None,
    train_iters: int | None = None,
    from_generalist: bool = False,
    seed: int | None = None,
    distill_progress: ProgressFn | None = None,
    device: torch.device = CPU,
) -> SpecialistPolicy:
    """The policy of `collect --policy sac`: a fresh specialist, or (`from_generalist`) the one
    distilled for this (G, ξ) by `sgmorph distill`, distilled now from the newest generalist if
    there is none; its replay starts with the stored episodes of this (G, ξ). It acts and
    trains on `device`."""
    config = config or LearningConfig()
    if seed is not None:
        torch.manual_seed(seed)
    started_from = None
    if from_generalist:
        specialist, started_from = _distilled(store, morphology, design, config, seed, distill_progress, device)
    else:
        specialist = Specialist(observation_size(morphology.dof), morphology.dof, config.sac, device)
    iters = config.sac.train_iters if train_iters is None else train_iters
    policy = SpecialistPolicy(specialist, iters, seed)
    policy.started_from = started_from
    stored = any(r["morphology"] == morphology.id for r in store.morphologies(morphology.family))
    did = design_id(design)
    if stored and any(r["design_id"] == did for r in store.designs(morphology.family, morphology.id)):
        t = store.load_transitions(morphology.family, morphology.id, design_ids=[did])
        policy.add(t.obs_global, t.obs_nodes, t.action, t.reward, t.next_obs_global, t.next_obs_nodes, t.terminated)
    return policy

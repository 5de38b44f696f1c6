"""Run a policy on a PyBullet robot built from (G, ξ) and commit its episodes to the store.

    from sgmorph.collect import RandomPolicy, collect
    result = collect(Store(root), morphology, "random", episodes=10, policy=RandomPolicy(seed=0), seed=0)
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, Sequence

import numpy as np

from sgmorph.measures import best_episodic_return
from sgmorph.interrupts import Aborted, Interrupted, whole
from sgmorph.morphology import Morphology, design_id
from sgmorph.sim import EPISODE_STEPS, MorphEnv
from sgmorph.store import Episode, Store
from sgmorph.store.provenance import DEFAULT_PURPOSE, batch_provenance, check_purpose, policy_record


class Policy(Protocol):
    """What collect drives: `act` per step; `observe` after each episode (online training hook)."""

    name: str

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray: ...

    def observe(self, episode: Episode) -> dict[str, float] | None: ...


class RandomPolicy:
    """Uniform random actions in [-1, 1] per node."""

    name = "random"

    def __init__(self, num_nodes: int, seed: int | None = None) -> None:
        self.num_nodes = num_nodes
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, self.num_nodes).astype(np.float32)

    def observe(self, episode: Episode) -> dict[str, float] | None:
        return None


def run_episode(env: MorphEnv, policy: Policy, seed: int | None) -> Episode:
    """One episode of `policy` on `env`, recorded as arrays."""
    obs, _ = env.reset(seed=seed)
    observations, actions, rewards, terminated, truncated = [obs], [], [], [], []
    while True:
        action = np.asarray(policy.act(obs), dtype=np.float32)
        obs, reward, term, trunc, _ = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        terminated.append(term)
        truncated.append(trunc)
        if term or trunc:
            break
    g, nodes = env.split_observation(np.stack(observations).astype(np.float32))
    return Episode(
        obs_global=g[:-1],
        obs_nodes=nodes[:-1],
        action=np.stack(actions),
        reward=np.asarray(rewards, dtype=np.float32),
        next_obs_global=g[1:],
        next_obs_nodes=nodes[1:],
        terminated=np.asarray(terminated),
        truncated=np.asarray(truncated),
        source="sim",
        policy=getattr(policy, "name", type(policy).__name__),
        seed=seed,
    )


def collect(
    store: Store | None,
    morphology: Morphology,
    design: Sequence[float] | np.ndarray | str,
    episodes: int,
    policy: Policy,
    seed: int | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    flush_every: int = 10,
    max_steps: int = EPISODE_STEPS,
    purpose: str = DEFAULT_PURPOSE,
) -> dict[str, Any]:
    """Run `episodes` episodes of `policy` on the robot (morphology, design) and write them.

    design: a vector or 'random' (sampled with `seed`). Episodes are committed to the store
    in batches of `flush_every` (one Parquet file pair per batch); on Ctrl-C the finished
    episodes not yet committed are committed too and Interrupted says how many the store got
    (a kill keeps the batches committed before it). Episode k resets with seed `seed + k`.
    Each batch records its provenance (sgmorph.store.provenance): the policy (with a stored
    specialist's model id, from the policy's `provenance` dict if it has one), `seed`, `purpose`
    (one of PURPOSES: "evaluation" episodes are kept out of training unless asked for), the
    sgmorph version, the command line and the host with the device the policy ran on.
    store None runs the episodes and writes nothing (`collect --no-store`); the result's
    episode_ids is then empty.
    `progress(event)` is called after each episode with episode, episodes, steps, return,
    committed (ids written after this episode, possibly empty) and the policy's observe() stats.
    """
    check_purpose(purpose)
    if isinstance(design, str):
        design = morphology.design_space.sample(seed=seed) if design == "random" else morphology.validate_design(design)
    x = morphology.validate_design(design)
    env = MorphEnv(morphology, x, max_steps=max_steps)
    extra = dict(getattr(policy, "provenance", {}))
    name = getattr(policy, "name", type(policy).__name__)
    provenance = batch_provenance(
        {"command": "collect", "max_steps": max_steps, **extra, "purpose": purpose,
         "policy": policy_record(name, extra), "host": {"device": str(getattr(policy, "device", "cpu"))}},
        name, seed)
    ids: list[str] = []
    pending: list[Episode] = []
    returns: list[float] = []
    steps = 0
    try:
        for k in range(episodes):
            ep = run_episode(env, policy, None if seed is None else seed + k)
            ep.provenance = provenance
            pending.append(ep)  # finished: kept even if Ctrl-C comes while the policy trains on it
            returns.append(ep.episode_return)
            steps += len(ep)
            stats = policy.observe(ep) or {}
            committed: list[str] = []
            if store is None:
                pending = []
            elif len(pending) >= flush_every or k == episodes - 1:
                with whole():  # a Ctrl-C here comes after the commit, not between its two files
                    committed, pending = store.write_episodes(morphology, x, pending), []
                    ids += committed
            if progress is not None:
                progress({"episode": k + 1, "episodes": episodes, "steps": len(ep), "return": ep.episode_return,
                          "committed": committed, **stats})
    except KeyboardInterrupt as exc:
        if isinstance(exc, Aborted):
            raise
        if store is None:
            raise Interrupted(f"collect stopped after {len(returns)} of {episodes} episodes (with no store, nothing was written)") from None
        ids += store.write_episodes(morphology, x, pending)  # a second Ctrl-C here aborts (Aborted)
        raise Interrupted(f"collect stopped after {len(ids)} of {episodes} episodes: committed {len(ids)} "
                          f"finished episode{'s' if len(ids) != 1 else ''} to the store {store.root} "
                          "(the episode being run is dropped)") from None
    finally:
        env.close()
    return {
        "family": morphology.family,
        "morphology": morphology.id,
        "design_id": design_id(x),
        "design": x.tolist(),
        "episodes": len(ids) if store is not None else len(returns),
        "steps": steps,
        "mean_return": float(np.mean(returns)) if returns else None,
        "best_return": best_episodic_return(returns) if returns else None,
        "episode_ids": ids,
        "purpose": purpose,
        "stored": store is not None,
    }

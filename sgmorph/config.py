"""Every tunable of sgmorph under one name, the paper's values as defaults.

The learning core's hyperparameters are the Appendix table "Hyperparameters" of the paper:
(a) MLP SAC, (b) Graph-SAC, (c) Transfer Learning. A config file (JSON or YAML) and
command-line overrides (`--set section.key=value`) change them; the resulting config is saved
with every checkpoint (see sgmorph.nn.checkpoint). A co-adaptation scale
(sgmorph.coadapt.scales) overrides them by the same names. The design advisor's search
settings are the DEFAULT_* constants below; the commands read their defaults from here.

Example config file (YAML)::

    graph_sac:
      iterations: 2000
    distill:
      iterations: 5000
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import yaml

from sgmorph.errors import SgmorphError
from sgmorph.userfiles import read_yaml


PRECISIONS = ("auto", "float32", "bfloat16")
"""Values of the `precision` settings (sgmorph.nn.precision); "auto" is bfloat16 where the CPU has it natively."""
OBJECTIVE_STATES = ("start", "trajectory", "both")
"""What the design objective o(ξ, G) averages over: step-0 states of stored episodes (the
paper's start states s0, "for an unbiased objective"), states along stored trajectories (any
step, any design of the graph), or half of each (sgmorph.design.advisor.objective_states)."""
DEFAULT_OBJECTIVE_STATES = "start"
"""The paper's choice; docs/advisor.md has the measurement against the others."""
TWIN_REDUCTIONS = ("min", "mean")
"""How a design's score combines the generalist's two Q heads: the pessimistic min (as
Graph-SAC's policy loss) or their mean."""
DEFAULT_TWIN = "min"
SCORE_HEADS = ("q", "mc")
"""What the design objective reads at (s0, π(s0), ξ): the twin critic Q (the paper's Eq. mopt)
or the design head regressed on Monte-Carlo returns-to-go (a generalist trained with
graph_sac.mc_head; sgmorph.rl.graph_sac.design_head_loss)."""
DEFAULT_SCORE_HEAD = "q"
DEFAULT_GAP_PENALTY = 0.0
"""Conservatism: the score subtracts this many twin gaps (max_k Q_k - min_k Q_k)."""
DEFAULT_TRUST_RADIUS = 0.25
"""Trust region: the design search stays within this distance of a stored design of the graph
(RMS over parameters in normalised [-1, 1] units; 0 or below: no trust region)."""
PSO_BOUNDARIES = ("reflective", "periodic", "nearest")
"""What PSO does with a particle that leaves [-1, 1]: bounce back, wrap around to the other
bound, or stop at the bound (pyswarms' boundary strategies)."""
DEFAULT_BOUNDARY = "reflective"
DEFAULT_PARTICLES = 80
"""PSO particles per graph (paper, Appendix "Continuous Design Optimization")."""
DEFAULT_PSO_ITERS = 50
"""PSO iterations per graph of `propose` and of a co-adaptation run (paper)."""
LANDSCAPE_PSO_ITERS = 10
"""PSO iterations of `landscape`, whose particles only mark where the search goes on the map."""
DEFAULT_START_STATES = 32
"""States per graph the objective averages over (a seeded random subset of the stored ones)."""
DEFAULT_MIN_EVALUATIONS = 1
"""Evaluation episodes a stored design needs to count in the advisor's calibration."""
ADVISORS = ("q", "gp", "hybrid", "auto")
"""`propose --advisor`: the generalist's score (q), a GP on the evaluated designs (gp), the GP with
the score as its prior mean (hybrid), or the one the labels per graph call for (auto:
sgmorph.design.gp.auto_advisor)."""
DEFAULT_ADVISOR = "q"
DEFAULT_TRAINING_LABELS = False
"""Whether designs without evaluation episodes are labelled by their training episodes (best
return) for the learned advisors (sgmorph.store.labels); off until the benchmark says otherwise."""


def setting(default: Any, help: str) -> Any:
    """A dataclass field with its default and the help of the flag it becomes
    (sgmorph.coadapt.scales.Scale, sgmorph.quickstart.QuickstartPlan)."""
    return field(default=default, metadata={"help": help})


class ConfigError(SgmorphError):
    """A config file or override names an unknown key or holds a value of the wrong type or range."""


@dataclass
class Learner:
    """The settings every learner has: its optimiser's learning rates and its precision."""

    actor_lr: float = 5e-4
    critic_lr: float = 5e-4
    precision: str = "auto"
    """Hidden-layer matrix products in updates: auto, float32 or bfloat16 (sgmorph.nn.precision)."""


@dataclass
class SoftActorCritic(Learner):
    """The settings both SAC learners have (paper, Appendix tables (a) and (b))."""

    gamma: float = 0.975
    tau: float = 0.01
    alpha: float = 0.01
    """Temperature; the specialist uses alpha / N for N action dimensions."""
    log_std_min: float = -20.0
    log_std_max: float = 2.0


@dataclass
class SACConfig(SoftActorCritic):
    """MLP SAC, the specialist (paper, Appendix table (a))."""

    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    batch_size: int = 256
    hidden: tuple[int, ...] = (200, 200, 200)
    train_iters: int = 1000
    """Updates after each episode (`collect --policy sac`, a co-adaptation run's specialist)."""
    replay_size: int = 1_000_000


@dataclass
class GraphSACConfig(SoftActorCritic):
    """Graph-SAC, the generalist (paper, Appendix table (b))."""

    batch_per_graph: int = 128
    """Transitions a batch takes from each of its (G, ξ) pairs."""
    graphs_per_batch: int = 5
    """(G, ξ) pairs in a batch: the current design's and random others."""
    # The network (sgmorph.nn.gnn): a node's hidden state h^i, the hidden layers of the per-node
    # outputs (action, Q), the messages between neighbouring nodes and the message-passing rounds.
    hidden_state: int = 64
    output_hidden: tuple[int, ...] = (256, 256)
    message_size: int = 64
    rounds: int = 4
    iterations: int = 10_000
    """Updates made by one `train-generalist` run."""
    iters_per_episode: int = 100
    """Updates after each episode of a co-adaptation run."""
    n_step: int = 1
    """Rewards summed before the critic's target bootstraps (1: the paper's one-step target;
    sgmorph.rl.returns.n_step_window)."""
    mc_head: bool = False
    """Also train a design head on the stored episodes' Monte-Carlo returns-to-go (not in the
    paper; the advisor can score designs with it: sgmorph.rl.returns.returns_to_go)."""


GNN_ARCHITECTURE = ("hidden_state", "message_size", "rounds", "output_hidden", "mc_head")
"""The graph_sac settings that shape the generalist's weights (fixed once it is trained)."""


@dataclass
class DistillConfig(Learner):
    """GNN-to-MLP transfer (paper, Appendix table (c))."""

    iterations: int = 20_000
    """Transfer updates for one new design."""
    batch_size: int = 256
    """Imagined (s, a) pairs per transfer update."""
    dataset_size: int = 200_000
    """Number of imagined states (stored states of the same graph, design replaced)."""
    stored_action_fraction: float = 0.5
    """Share of imagined (s, a) pairs whose action is the stored one; the rest sample the GNN policy."""
    chunk_size: int = 8192
    """Imagined states per GNN forward pass when computing the targets."""


@dataclass
class LearningConfig:
    """The whole learning core: one section per algorithm."""

    sac: SACConfig = field(default_factory=SACConfig)
    graph_sac: GraphSACConfig = field(default_factory=GraphSACConfig)
    distill: DistillConfig = field(default_factory=DistillConfig)
    num_threads: int = 0
    """torch intra-op threads; 0 leaves torch's default."""

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dict (tuples become lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "LearningConfig":
        """Build a config from a (possibly partial) nested dict, e.g. a checkpoint's; unknown keys
        are an error, but for the RETIRED settings that older checkpoints hold."""
        kept = {section: {k: v for k, v in values.items() if f"{section}.{k}" not in RETIRED}
                if isinstance(values, dict) else values for section, values in data.items()}
        return _apply(cls(), kept, "")


RETIRED = ("graph_sac.compile",)
"""Settings that checkpoints of earlier versions hold and that this one no longer has."""


_CHOICES: dict[str, tuple[str, ...]] = {"precision": PRECISIONS}
"""Allowed values of the string settings, by key."""

_AT_LEAST_ONE = ("batch_size", "replay_size", "batch_per_graph", "graphs_per_batch", "hidden_state",
                 "message_size", "rounds", "iterations", "dataset_size", "chunk_size", "n_step")
_BOUNDS: dict[str, tuple[Callable[[float], bool], str]] = {
    "gamma": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "tau": (lambda v: 0 < v <= 1, "in (0, 1]"),
    "stored_action_fraction": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "actor_lr": (lambda v: v > 0, "above 0"),
    "critic_lr": (lambda v: v > 0, "above 0"),
    "alpha": (lambda v: v >= 0, "0 or more"),
    "train_iters": (lambda v: v >= 0, "0 or more"),
    "iters_per_episode": (lambda v: v >= 0, "0 or more"),
    "num_threads": (lambda v: v >= 0, "0 or more"),
    **{key: (lambda v: v >= 1, "1 or more") for key in _AT_LEAST_ONE},
}
"""Allowed ranges of the numeric settings, by key (a key means the same in every section)."""


def _coerce(value: Any, current: Any, where: str) -> Any:
    coerced = _coerce_type(value, current, where)
    check, allowed = _BOUNDS.get(where.rsplit(".", 1)[-1], (None, ""))
    if check is not None and not check(coerced):
        raise ConfigError(f"config {where}: must be {allowed}, got {value!r}")
    return coerced


def _coerce_type(value: Any, current: Any, where: str) -> Any:
    if isinstance(current, str):
        key = where.rsplit(".", 1)[-1]
        if isinstance(value, str) and value in _CHOICES.get(key, (value,)):
            return value
        if key in _CHOICES:
            raise ConfigError(f"config {where}: expected one of {', '.join(_CHOICES[key])}, got {value!r}")
    elif isinstance(current, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(current, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif isinstance(current, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):  # YAML 1.1 reads 1e-4 (no dot) as a string
            try:
                return float(value)
            except ValueError:
                pass
    elif isinstance(current, tuple):
        if isinstance(value, (list, tuple)) and all(isinstance(v, int) and v > 0 for v in value):
            return tuple(value)
    raise ConfigError(f"config {where}: expected {type(current).__name__}, got {value!r}")


def _apply(obj: Any, data: dict[str, Any], prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"config {prefix.rstrip('.') or '(top level)'}: expected a mapping, got {data!r}")
    names = {f.name for f in dataclasses.fields(obj)}
    changes: dict[str, Any] = {}
    for key, value in data.items():
        where = f"{prefix}{key}"
        if key not in names:
            raise ConfigError(f"config: unknown key {where!r} (known: {', '.join(sorted(names))})")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            changes[key] = _apply(current, value, where + ".")
        else:
            changes[key] = _coerce(value, current, where)
    result = dataclasses.replace(obj, **changes)
    if hasattr(result, "log_std_min") and result.log_std_min >= result.log_std_max:
        raise ConfigError(f"config {prefix}log_std_min must be below {prefix}log_std_max "
                          f"({result.log_std_min} >= {result.log_std_max})")
    return result


def parse_override(text: str) -> dict[str, Any]:
    """'graph_sac.iterations=500' -> {'graph_sac': {'iterations': 500}} (value parsed as YAML)."""
    return nest(dict([parse_setting(text)]))


def parse_setting(text: str) -> tuple[str, Any]:
    """'graph_sac.iterations=500' -> ('graph_sac.iterations', 500) (value parsed as YAML)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r} must look like section.key=value")
    try:
        return key.strip(), yaml.safe_load(raw)
    except yaml.YAMLError:
        raise ConfigError(f"override {text!r}: cannot parse the value") from None


def nest(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """{'graph_sac.iterations': 500, 'sac.tau': 0.1} -> {'graph_sac': {'iterations': 500}, 'sac': {'tau': 0.1}}."""
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        node = nested
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return nested


def with_overrides(config: LearningConfig, overrides: Mapping[str, Any]) -> LearningConfig:
    """`config` with the settings named 'section.key' replaced, checked as a config file's."""
    return _apply(config, nest(overrides), "")


def load_config(
    path: str | Path | None = None, overrides: Iterable[str] = (), base: LearningConfig | None = None
) -> LearningConfig:
    """`base` (default: the paper's defaults), then the config file (JSON or YAML) if given, then
    each override. A resumed training passes the config of the checkpoint it continues as base."""
    config = base or LearningConfig()
    if path is not None:
        path = Path(path)
        data = read_yaml(path, "config file", ConfigError)
        try:
            config = _apply(config, data or {}, "")
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    for text in overrides:
        config = _apply(config, parse_override(text), "")
    return config

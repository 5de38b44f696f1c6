"""What a co-adaptation run builds, derived from its settings alone, and how far it got,
derived from its store alone.

A run is (family, method, scale, seed[, GNN prior]); its store is `<runs>/<run id>/`.
Cycle i of the run is either a design of the initial pool (2 random designs per graph,
in graph order), an exploitation cycle (the design chosen by the advisor, recorded in the
store's `proposals` before its first episode) or an exploration cycle (a random graph and
design). Random choices are drawn from generators seeded by (run seed, cycle index), so a
restarted run recomputes the same plan. Episode k of cycle i is collected with the reset
seed `episode_seed(run seed, i, k)`; counting the stored episodes whose seed falls in a
cycle's range says how many of its episodes are committed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from sgmorph.coadapt.scales import Scale
from sgmorph.config import PRECISIONS
from sgmorph.errors import SgmorphError
from sgmorph.morphology import Family, Morphology, load_family
from sgmorph.outputs import write_text_atomic
from sgmorph.store import Store

@dataclass(frozen=True)
class Method:
    """What one method of the paper's ablation ("Comparisons and Ablation Study") does."""

    name: str
    advisor: str | None
    """Who chooses the exploitation designs: "generalist" (PSO of Eq. mopt), "predictor" (PSO
    of the GNN return predictor), or None (no exploitation: every cycle explores at random)."""
    learns_generalist: bool
    """Trains the GNN generalist on every episode."""
    transfer: bool
    """Specialists of designs after the initial pool start from the generalist (distillation)."""
    generalist_acts: bool
    """The generalist itself collects after the initial pool (no specialists)."""


METHOD_TABLE: dict[str, Method] = {m.name: m for m in (
    Method("sgmorph", "generalist", learns_generalist=True, transfer=True, generalist_acts=False),
    Method("random", None, learns_generalist=False, transfer=False, generalist_acts=False),
    Method("predictor", "predictor", learns_generalist=True, transfer=True, generalist_acts=False),
    Method("gnn-only", "generalist", learns_generalist=True, transfer=False, generalist_acts=True),
    Method("no-transfer", "generalist", learns_generalist=True, transfer=False, generalist_acts=False),
)}
METHODS = tuple(METHOD_TABLE)
"""The paper's method and the baselines of its ablation, by name."""

CycleKind = Literal["initial", "exploit", "explore"]

EPISODE_STRIDE = 10_000
"""Reset seeds reserved per cycle (a cycle has fewer episodes than this)."""
CYCLE_STRIDE = 1_000
"""Cycles per run seed in the reset-seed layout."""
RUN_FILE = "coadapt.json"
"""The run's settings, written once into its store folder (plus the devices it ran on)."""
RUN_DEVICES = "devices"
"""Key of coadapt.json listing the devices the run has trained on (not a setting: a run
resumed on another device is the same run)."""


class RunError(SgmorphError):
    """A run cannot start: a bad method, seed or family, or a run folder made with other settings."""


@dataclass(frozen=True)
class RunSpec:
    """The settings that name a run; the same settings always give the same plan."""

    env: str
    method: str
    scale_name: str
    scale: Scale
    seed: int = 0
    gnn_prior: float = 0.0
    precision: str = "auto"
    """Matrix-product precision of every update and objective (sgmorph.nn.precision); a run with
    an explicit float32 or bfloat16 gets its own run id."""
    family: Family = field(default=None, compare=False, repr=False)  # type: ignore[assignment]  # set in __post_init__
    """The family `env` names, as sgmorph.morphology.find_family found it (not given: a built-in
    family or one on $SGMORPH_FAMILY_PATH, loaded here); not a setting of the run, its name `env` is."""

    def __post_init__(self) -> None:
        if self.family is None:
            try:
                object.__setattr__(self, "family", load_family(self.env))
            except SgmorphError as exc:
                raise RunError(str(exc)) from None
        elif self.family.name != self.env:
            raise RunError(f"the run's env {self.env!r} is not the name of its family {self.family.name!r}")
        if self.method not in METHODS:
            raise RunError(f"unknown method {self.method!r} (known: {', '.join(METHODS)})")
        if self.precision not in PRECISIONS:
            raise RunError(f"--precision must be one of {', '.join(PRECISIONS)}, not {self.precision!r}")
        if self.seed < 0:
            raise RunError(f"--seed must be at least 0, got {self.seed}")
        if self.gnn_prior < 0 or (self.gnn_prior > 0 and self.method != "sgmorph"):
            raise RunError("--gnn-prior takes a weight ≥ 0 and applies to --method sgmorph only")
        if self.scale.episodes_per_design >= EPISODE_STRIDE or self.scale.initial_episodes >= EPISODE_STRIDE:
            raise RunError(f"at most {EPISODE_STRIDE - 1} episodes per design")
        if num_cycles(self) > CYCLE_STRIDE:
            raise RunError(f"at most {CYCLE_STRIDE} designs per run (initial pool included)")

    @property
    def label(self) -> str:
        """The method as reported: e.g. sgmorph, or sgmorph+prior0.1 with a GNN prior."""
        return self.method if self.gnn_prior == 0 else f"{self.method}+prior{self.gnn_prior:g}"

    @property
    def scale_tag(self) -> str:
        """The scale's name, plus the hash of its values where they differ from the named scale's."""
        from sgmorph.coadapt.scales import SCALES

        return self.scale_name if SCALES.get(self.scale_name) == self.scale else f"{self.scale_name}~{self.scale.digest()}"

    @property
    def run_id(self) -> str:
        """env-method-scale-sSEED[-precision] (scale as scale_tag)."""
        suffix = "" if self.precision == "auto" else f"-{self.precision}"
        return f"{self.env}-{self.label}-{self.scale_tag}-s{self.seed}{suffix}"

    def to_dict(self) -> dict[str, Any]:
        """What coadapt.json holds."""
        return {"run_id": self.run_id, "env": self.env, "method": self.method, "label": self.label,
                "scale_name": self.scale_name, "scale": self.scale.to_dict(), "seed": self.seed,
                "gnn_prior": self.gnn_prior} | ({} if self.precision == "auto" else {"precision": self.precision})

    @classmethod
    def from_dict(cls, data: dict[str, Any], family: Family | None = None) -> "RunSpec":
        """Inverse of to_dict (what coadapt.json holds), with the family its env names."""
        try:
            scale = Scale(**data["scale"])
        except TypeError as exc:  # a key this version does not know (e.g. a count that became a setting)
            raise RunError(f"a run of other scale values than this sgmorph knows ({exc})") from None
        return cls(data["env"], data["method"], data["scale_name"], scale, data["seed"],
                   data["gnn_prior"], data.get("precision", "auto"), family)


@dataclass(frozen=True)
class Cycle:
    """One design cycle of the plan (the design of an exploitation cycle comes from the advisor)."""

    index: int
    kind: CycleKind
    episodes: int
    seed: int
    """Reset seed of the cycle's first episode (episode k uses seed + k)."""
    morphology: Morphology | None = None
    design: np.ndarray | None = None


def pool_graphs(family: Family, scale: Scale) -> list[Morphology]:
    """The candidate graphs P_G: the family's graphs (only the first `scale.graphs` if set)."""
    graphs = list(family.morphologies)
    if scale.graphs > len(graphs):  # else --graphs 99 and --graphs 0 would be one plan under two run ids
        raise RunError(f"--graphs {scale.graphs}: family {family.name!r} has {len(graphs)} graphs (0 uses all)")
    return graphs[: scale.graphs] if scale.graphs else graphs


def episode_seed(run_seed: int, cycle: int, k: int) -> int:
    """Reset seed of episode k of cycle `cycle`."""
    return (run_seed * CYCLE_STRIDE + cycle) * EPISODE_STRIDE + k


def cycle_of_seed(seed: int) -> int:
    """Inverse of episode_seed for the cycle index."""
    return (seed // EPISODE_STRIDE) % CYCLE_STRIDE


def num_cycles(spec: RunSpec) -> int:
    """Initial pool plus the design cycles."""
    return 2 * len(pool_graphs(spec.family, spec.scale)) + spec.scale.cycles


def cycle_at(spec: RunSpec, index: int) -> Cycle:
    """Cycle `index` of the run: initial pool first, then exploitation and exploration alternating
    (exploitation first; every cycle is exploration for the random method)."""
    graphs = pool_graphs(spec.family, spec.scale)
    pool = 2 * len(graphs)
    if index >= pool + spec.scale.cycles:
        raise IndexError(index)
    seed = episode_seed(spec.seed, index, 0)
    if index < pool:
        morphology = graphs[index // 2]
        design = morphology.design_space.sample(seed=np.random.default_rng([spec.seed, 0, index]))
        return Cycle(index, "initial", spec.scale.initial_episodes, seed, morphology, design)
    exploit = METHOD_TABLE[spec.method].advisor is not None and (index - pool) % 2 == 0
    if exploit:
        return Cycle(index, "exploit", spec.scale.episodes_per_design, seed)
    rng = np.random.default_rng([spec.seed, 1, index])
    morphology = graphs[int(rng.integers(len(graphs)))]
    return Cycle(index, "explore", spec.scale.episodes_per_design, seed, morphology, morphology.design_space.sample(seed=rng))


def generalist_start_cycle(spec: RunSpec) -> int:
    """First cycle whose episodes train the generalist: the one that brings the stored designs
    of the initial pool to `gnn_start_fraction` of the pool."""
    pool = 2 * len(pool_graphs(spec.family, spec.scale))
    return max(0, int(np.ceil(spec.scale.gnn_start_fraction * pool)) - 1)


def read_run_file(path: Path) -> dict[str, Any]:
    """The settings object in a run's coadapt.json (RunError if it is unreadable or not an object)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunError(f"{path}: not a co-adaptation run ({exc})") from None
    if not isinstance(data, dict):
        raise RunError(f"{path}: not a co-adaptation run (holds {type(data).__name__}, not the run's settings)")
    return data


def _flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"scale": {"cycles": 2}} -> {"scale.cycles": 2}, to name what differs."""
    flat: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def open_run(runs: str | Path, spec: RunSpec) -> Store:
    """The run's store; writes coadapt.json on first use and refuses a folder of other settings."""
    if Path(runs).exists() and not Path(runs).is_dir():
        raise RunError(f"--runs {runs}: is a file, not a folder of runs")
    root = Path(runs) / spec.run_id
    path = root / RUN_FILE
    if path.exists():
        stored = {k: v for k, v in read_run_file(path).items() if k != RUN_DEVICES}
        wanted = json.loads(json.dumps(spec.to_dict()))
        if stored != wanted:
            stored, wanted = _flat(stored), _flat(wanted)
            keys = sorted(k for k in stored.keys() | wanted.keys() if stored.get(k) != wanted.get(k))
            raise RunError(f"{path} holds a run with other settings ({', '.join(keys)}); use another --runs folder")
    else:
        write_text_atomic(path, json.dumps(spec.to_dict(), indent=2, sort_keys=True))
    return Store(root)


def committed_episodes(store: Store) -> dict[int, int]:
    """Committed episodes per cycle index, from the reset seeds of the stored episodes."""
    rows = store.query(
        f"SELECT (seed // {EPISODE_STRIDE}) % {CYCLE_STRIDE} AS cycle, count(*) AS n FROM episodes "
        "WHERE seed IS NOT NULL GROUP BY ALL"
    )
    return {int(r["cycle"]): int(r["n"]) for r in rows}


def recorded_choices(store: Store, run_id: str) -> dict[int, dict[str, Any]]:
    """The proposals rows selected for the run's exploitation cycles, by cycle (the first recorded wins)."""
    chosen: dict[int, dict[str, Any]] = {}
    for row in store.query("SELECT * FROM proposals ORDER BY created_at"):
        extra = json.loads(row.get("extra") or "{}")
        if extra.get("run") == run_id and extra.get("cycle") is not None and extra.get("selected"):
            chosen.setdefault(int(extra["cycle"]), row)
    return chosen


def recorded_choice(store: Store, run_id: str, cycle: int) -> dict[str, Any] | None:
    """The proposals row selected for an exploitation cycle of the run, if recorded."""
    return recorded_choices(store, run_id).get(cycle)

"""Morphology graphs, design spaces and morphologies (paper, Appendix "Morphology vs. Design").

A *morphology* is a graph G with one node per actuated joint (with its limb). A *design*
ξ is a vector of continuous parameters per node. The simulator builds a robot from
(G, ξ) alone.

numpy is imported inside the methods that use it, so that `sgmorph envs`, which lists
families, does not pay for importing it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from sgmorph.errors import DesignError
from sgmorph.morphology.physics import simulator_constants

if TYPE_CHECKING:
    import numpy as np

TORSO = -1
"""Parent index of a node mounted directly on the torso (the torso is not a node)."""

PARENT_TO_CHILD = 1.0
CHILD_TO_PARENT = -1.0
SIBLING = 0.0
"""Edge direction features. Nodes mounted on the torso share it as their common parent;
they are joined pairwise with direction 0 so that the graph is connected (docs/decisions.md)."""

BODY_FEATURES = ("mount", "lateral", "rest_angle", "depth")
"""The fixed node features f^i of the body layout (paper: h = MLP(s^i, f^i, m̂, h)): where the
node's leg is mounted along the torso (-1 back .. 1 front, the mount of the leg's torso joint),
its lateral offset (m), its limb's rest angle (rad) and its depth from the torso (0 for a limb
on the torso). See docs/learning.md, "What the generalist sees"."""
EDGE_FEATURES = ("direction", "mount_offset")
"""Edge features e_{j->i}: the direction (+1 parent->child, -1 child->parent, 0 between limbs on
the torso) and, between limbs on the torso, (mount_i - mount_j) / 2: positive on an edge that
points forwards, so that a back-to-front edge differs from a front-to-back one."""


@dataclass(frozen=True)
class MorphGraph:
    """A tree of actuated joints: node names, the parent of each node (TORSO for the root
    limbs), where each node sits on the body, and the derived bidirectional edge list.

    `mount`, `lateral` and `rest_angle` are per node (NodeSpec's values; zeros if not given);
    two graphs with the same tree but legs mounted elsewhere are different graphs."""

    nodes: tuple[str, ...]
    parents: tuple[int, ...]
    mount: tuple[float, ...] = ()
    lateral: tuple[float, ...] = ()
    rest_angle: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.nodes)
        if len(self.parents) != n:
            raise ValueError("nodes and parents differ in length")
        for name in ("mount", "lateral", "rest_angle"):
            values = getattr(self, name)
            if not values:
                object.__setattr__(self, name, (0.0,) * n)
            elif len(values) != n:
                raise ValueError(f"{name} has {len(values)} values for {n} nodes")
        if len(set(self.nodes)) != n:
            raise ValueError("node names must be unique")
        for i, p in enumerate(self.parents):
            if p != TORSO and not 0 <= p < n:
                raise ValueError(f"node {self.nodes[i]!r}: parent index {p} out of range")
        for i in range(n):
            seen, j = set(), i
            while j != TORSO:
                if j in seen:
                    raise ValueError(f"node {self.nodes[i]!r}: the parents form a cycle")
                seen.add(j)
                j = self.parents[j]

    @property
    def num_nodes(self) -> int:
        return len(self.nodes)

    def chain(self, i: int) -> list[int]:
        """Node i and its ancestors, up to the limb on the torso that its leg starts from."""
        nodes = [i]
        while self.parents[nodes[-1]] != TORSO:
            nodes.append(self.parents[nodes[-1]])
        return nodes

    def leg_mount(self, i: int) -> float:
        """Where node i's leg is mounted along the torso: the mount of its root limb."""
        return self.mount[self.chain(i)[-1]]

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (edge_index [2, E] of (source, target) int64, features [E, len(EDGE_FEATURES)] float32)."""
        import numpy as np
        src: list[int] = []
        dst: list[int] = []
        features: list[tuple[float, float]] = []
        roots = [i for i, p in enumerate(self.parents) if p == TORSO]
        for i, p in enumerate(self.parents):
            if p != TORSO:
                src += [p, i]
                dst += [i, p]
                features += [(PARENT_TO_CHILD, 0.0), (CHILD_TO_PARENT, 0.0)]
        for a in roots:
            for b in roots:
                if a != b:
                    src.append(a)
                    dst.append(b)
                    features.append((SIBLING, 0.5 * (self.mount[b] - self.mount[a])))
        return (
            np.array([src, dst], dtype=np.int64).reshape(2, -1),
            np.array(features, dtype=np.float32).reshape(-1, len(EDGE_FEATURES)),
        )

    def body_features(self) -> np.ndarray:
        """The fixed node features f^i [N, len(BODY_FEATURES)] float32 (see BODY_FEATURES)."""
        import numpy as np
        return np.array(
            [[self.leg_mount(i), self.lateral[i], self.rest_angle[i], self.depth(i)] for i in range(self.num_nodes)],
            dtype=np.float32,
        ).reshape(-1, len(BODY_FEATURES))

    def depth(self, i: int) -> int:
        """Number of limbs between node i and the torso (root limbs have depth 0)."""
        return len(self.chain(i)) - 1

    def permuted(self, order: list[int]) -> "MorphGraph":
        """The same graph with node k of the result being node order[k] of this one."""
        new_index = {old: new for new, old in enumerate(order)}
        parents = tuple(
            TORSO if self.parents[old] == TORSO else new_index[self.parents[old]] for old in order
        )
        return MorphGraph(
            tuple(self.nodes[old] for old in order),
            parents,
            tuple(self.mount[old] for old in order),
            tuple(self.lateral[old] for old in order),
            tuple(self.rest_angle[old] for old in order),
        )


@dataclass(frozen=True)
class Param:
    """One design parameter kind, repeated on every node (e.g. limb length)."""

    name: str
    low: float
    high: float
    unit: str = ""


@dataclass(frozen=True)
class DesignSpace:
    """The continuous design parameters of a graph: `params` on each of its nodes.

    Design vectors are node-major: [node0.param0, node0.param1, node1.param0, ...].
    """

    node_names: tuple[str, ...]
    params: tuple[Param, ...]

    @property
    def dim(self) -> int:
        return len(self.node_names) * len(self.params)

    @property
    def params_per_node(self) -> int:
        return len(self.params)

    @property
    def names(self) -> list[str]:
        return [f"{n}.{p.name}" for n in self.node_names for p in self.params]

    @property
    def low(self) -> np.ndarray:
        import numpy as np
        return np.tile(np.array([p.low for p in self.params], dtype=np.float64), len(self.node_names))

    @property
    def high(self) -> np.ndarray:
        import numpy as np
        return np.tile(np.array([p.high for p in self.params], dtype=np.float64), len(self.node_names))

    def validate(self, design: Any) -> np.ndarray:
        """Return the design as a float64 array, or raise DesignError naming the problem."""
        import numpy as np
        try:
            x = np.asarray(design, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise DesignError(f"design is not a list of numbers: {exc}") from None
        if x.size != self.dim:
            raise DesignError(
                f"design has {x.size} values but this morphology needs {self.dim} "
                f"({', '.join(self.names)})"
            )
        if not np.all(np.isfinite(x)):
            raise DesignError("design contains NaN or infinite values")
        low, high = self.low, self.high
        for name, v, lo, hi in zip(self.names, x, low, high):
            if not lo - 1e-9 <= v <= hi + 1e-9:
                raise DesignError(f"design value {name}={v:g} is outside [{lo:g}, {hi:g}]")
        return np.clip(x, low, high)

    def normalise(self, design: np.ndarray) -> np.ndarray:
        """Map designs (..., dim) from their bounds to [-1, 1]."""
        import numpy as np
        low, high = self.low, self.high
        return 2.0 * (np.asarray(design) - low) / (high - low) - 1.0

    def denormalise(self, unit: np.ndarray) -> np.ndarray:
        """Inverse of normalise: map (..., dim) from [-1, 1] to the bounds."""
        import numpy as np
        low, high = self.low, self.high
        return low + (np.asarray(unit) + 1.0) * 0.5 * (high - low)

    def sample(self, n: int | None = None, seed: int | np.random.Generator | None = None) -> np.ndarray:
        """Uniform random designs: shape (dim,) if n is None, else (n, dim)."""
        import numpy as np
        rng = np.random.default_rng(seed)
        shape = (self.dim,) if n is None else (n, self.dim)
        return rng.uniform(self.low, self.high, size=shape)

    def node_features(self, design: np.ndarray) -> np.ndarray:
        """Per-node design features ξ^i: normalised design reshaped to (..., N, d)."""
        import numpy as np
        x = self.normalise(design)
        return x.reshape(*x.shape[:-1], len(self.node_names), len(self.params)).astype(np.float32)

    def as_dict(self, design: np.ndarray) -> dict[str, float]:
        import numpy as np
        return {name: float(v) for name, v in zip(self.names, np.asarray(design).reshape(-1))}


def design_id(design: np.ndarray) -> str:
    """A stable short id of a design vector (rounded to 1e-6 so float noise does not split it)."""
    import numpy as np
    rounded = np.round(np.asarray(design, dtype=np.float64).reshape(-1), 6) + 0.0
    return "d" + hashlib.sha1(rounded.tobytes()).hexdigest()[:10]


IDENTITY_DEFAULTS: dict[str, dict[str, Any]] = {
    "torso": {},
    "limb": {"friction": 0.8},
    "motor": {"armature": 0.1},
    "terrain": {"type": "flat"},
    "termination": {"max_abs_pitch": 1.25},
}
"""What the simulator assumes for a setting a family file leaves out: a file that spells out a
default describes the same body as one that omits it."""
STAIRS_DEFAULTS = {"step_length": 0.8, "step_height": 0.04, "steps": 12, "start": 1.0}
IDENTITY_SETTINGS = {
    "torso": ("length", "radius", "mass"),
    "limb": ("radius", "density", "friction"),
    "motor": ("max_torque", "range", "damping", "stiffness", "armature"),
    "terrain": ("type", "step_length", "step_height", "steps", "start"),
    "termination": ("max_abs_pitch",),
}
"""The family settings in a body's identity (docs/robots.md, "What counts as a new body").
torso.head_length and torso.head_angle are left out: only pictures draw the head."""


LEGACY_SIMULATOR = {"simulator.time_step": 0.004125, "simulator.frame_skip": 4.0, "simulator.gravity": -9.81,
                    "simulator.ground_friction": 0.9}
"""The simulator constants of every sgmorph before they joined the identity: a body stored with
an identity without them was simulated with these (docs/robots.md, "What counts as a new body")."""


def legacy_identity(identity: dict[str, Any]) -> dict[str, Any]:
    """A body's identity as stored before the simulator constants joined it, with the constants
    it was simulated with (LEGACY_SIMULATOR) in their place."""
    body = {k: v for k, v in identity.items() if not k.startswith("simulator.")}
    return {**body, **LEGACY_SIMULATOR}


def identity_difference(old: dict[str, Any], new: dict[str, Any]) -> tuple[str, Any, Any] | None:
    """(field, old value, new value) of the first field, in the order of `new`, in which two
    identities differ, else None. A field one of them lacks has the value None there."""
    for key in [*new, *(k for k in old if k not in new)]:
        if old.get(key) != new.get(key):
            return key, old.get(key), new.get(key)
    return None


def identity_hash(identity: dict[str, Any]) -> str:
    """16 hex digits naming an identity (the store names a morphologies file by it)."""
    return hashlib.sha1(json.dumps(identity, sort_keys=False).encode()).hexdigest()[:16]


def body_conflict(family: str, morphology_id: str, difference: tuple[str, Any, Any], where: str) -> str:
    """The one-line refusal of a changed body under an id that `where` ("the store X", say)
    already holds: family, id, the first field that differs with both values."""
    name, old, new = difference
    return (f"{family}/{morphology_id}: {name} is {_shown(new)} here but {_shown(old)} in {where}; "
            "a changed body needs a new id (give the morphology another id in its family file)")


def _shown(value: Any) -> str:
    return "missing" if value is None else json.dumps(value)


@dataclass(frozen=True)
class NodeSpec:
    """Where a node's joint sits and how its limb rests (body layout, not design)."""

    name: str
    parent: str
    mount: float = 0.0
    lateral: float = 0.0
    rest_angle: float = 0.0


@dataclass(frozen=True)
class Morphology:
    """One graph of a family with everything the simulator needs besides the design."""

    family: str
    id: str
    description: str
    graph: MorphGraph
    design_space: DesignSpace
    node_specs: tuple[NodeSpec, ...]
    torso: dict[str, float]
    limb: dict[str, float]
    motor: dict[str, float]
    terrain: dict[str, Any]
    termination: dict[str, float] = field(default_factory=dict)
    family_spec: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    """The whole family's spec as loaded (its `extends` applied), kept with every stored morphology
    so that a store can rebuild the family by name (sgmorph.morphology.resolve)."""

    @property
    def dof(self) -> int:
        return self.graph.num_nodes

    def validate_design(self, design: Any) -> np.ndarray:
        return self.design_space.validate(design)

    def identity(self) -> dict[str, Any]:
        """Every field that changes the simulated physics or the generalist's inputs, in a fixed
        order, with the simulator's defaults filled in: the graph (nodes, parents), each node's
        mount, lateral offset and rest angle, the design parameters with their bounds, and the
        torso, limb, motor, terrain and termination settings of IDENTITY_SETTINGS, and the
        simulator's own constants (physics.simulator_constants). Two bodies with equal identities
        give the same episodes for the same design and actions."""
        out: dict[str, Any] = {"nodes": list(self.graph.nodes), "parents": list(self.graph.parents)}
        for k, name in enumerate(self.graph.nodes):
            out[f"{name}.mount"] = float(self.graph.mount[k])
            out[f"{name}.lateral"] = float(self.graph.lateral[k])
            out[f"{name}.rest_angle"] = float(self.graph.rest_angle[k])
        out["params"] = [p.name for p in self.design_space.params]
        for p in self.design_space.params:
            out[f"params.{p.name}.low"] = float(p.low)
            out[f"params.{p.name}.high"] = float(p.high)
        settings = {"torso": self.torso, "limb": self.limb, "motor": self.motor, "terrain": self.terrain,
                    "termination": self.termination}
        for group, keys in IDENTITY_SETTINGS.items():
            given = {**IDENTITY_DEFAULTS[group], **settings[group]}
            if group == "terrain" and given.get("type") == "stairs":
                given = {**STAIRS_DEFAULTS, **given}
            if group == "terrain" and given.get("type") != "stairs":
                keys = ("type",)
            for key in keys:
                if key in given:
                    value = given[key]
                    out[f"{group}.{key}"] = value if isinstance(value, str) else float(value)
        return {**out, **simulator_constants()}

    def to_json(self) -> dict[str, Any]:
        """Graph and design space as plain JSON (used by `envs --json` and the store), with the
        family's spec (`family_spec`) from which the store rebuilds the family."""
        return {
            "family": self.family,
            "id": self.id,
            "description": self.description,
            "dof": self.dof,
            "nodes": list(self.graph.nodes),
            "parents": list(self.graph.parents),
            "params": [  # the order of DesignSpace.names, low and high, without numpy (envs lists these)
                {"name": f"{node}.{p.name}", "low": float(p.low), "high": float(p.high)}
                for node in self.design_space.node_names for p in self.design_space.params
            ],
            "params_per_node": [
                {"name": p.name, "low": p.low, "high": p.high, "unit": p.unit} for p in self.design_space.params
            ],
            "motor": dict(self.motor),
            "terrain": dict(self.terrain),
            "identity": self.identity(),
            "family_spec": self.family_spec,
        }

    def joints(self) -> list[dict[str, Any]]:
        """Each node's joint as a mapping for lab recordings needs it: its rest angle (rad, from a
        straight limb), its motor range (rad, from the rest pose; the simulator's joint limits),
        the same range from a straight limb, and the motor's torque limit (N·m), spring stiffness
        (N·m/rad, towards the rest pose) and damping (N·m·s/rad)."""
        r = float(self.motor["range"])
        return [
            {"name": n.name, "parent": n.parent, "mount": n.mount, "lateral": n.lateral, "rest_angle": n.rest_angle,
             "range": [-r, r], "range_from_straight": [n.rest_angle - r, n.rest_angle + r],
             "max_torque": float(self.motor["max_torque"]), "stiffness": float(self.motor["stiffness"]),
             "damping": float(self.motor["damping"])}
            for n in self.node_specs
        ]

    def to_dgl(self) -> Any:
        """Export the graph to a DGL graph: edge features in edata['direction'] and edata['mount_offset'],
        the body layout f^i in ndata['body'].

        DGL is optional (it is no dependency of sgmorph); it is imported only here.
        """
        try:
            import dgl  # type: ignore[import-not-found]
            import torch
        except ImportError:
            raise ImportError(
                "Morphology.to_dgl() needs DGL, which sgmorph does not install: pip install dgl"
            ) from None
        edge_index, features = self.graph.edges()
        g = dgl.graph((torch.from_numpy(edge_index[0]), torch.from_numpy(edge_index[1])), num_nodes=self.dof)
        g.edata["direction"] = torch.from_numpy(features[:, :1])
        g.edata["mount_offset"] = torch.from_numpy(features[:, 1:])
        g.ndata["body"] = torch.from_numpy(self.graph.body_features())
        return g

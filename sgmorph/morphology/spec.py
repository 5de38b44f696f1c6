"""Families of robots as data: JSON files validated against schemas/morphology.schema.json.

A family is found by name among the built-in families (sgmorph/morphology/families/),
the folders listed in $SGMORPH_FAMILY_PATH (separated by ':'), or given as a path to a
.json file.
"""

from __future__ import annotations

import copy
import json
import os
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from sgmorph.errors import SpecError, UnknownMorphologyError
from sgmorph.userfiles import read_json
from sgmorph.morphology.graph import TORSO, DesignSpace, MorphGraph, Morphology, NodeSpec, Param

BUILTIN_FAMILIES = ("halfcheetah", "crawler", "multiped", "multiped-stairs")
SETTINGS = ("torso", "limb", "motor", "terrain", "termination", "params", "morphologies")


@dataclass(frozen=True)
class Family:
    """A named family: its morphologies by id, in the order of the spec file."""

    name: str
    description: str
    source: str
    morphologies: tuple[Morphology, ...]

    def morphology(self, morphology_id: str) -> Morphology:
        for m in self.morphologies:
            if m.id == morphology_id:
                return m
        known = ", ".join(m.id for m in self.morphologies)
        raise UnknownMorphologyError(
            f"family {self.name!r} has no morphology {morphology_id!r} (known: {known})"
        )


@lru_cache(maxsize=1)
def _schema() -> dict[str, Any]:
    return json.loads(resources.files("sgmorph_schemas").joinpath("morphology.schema.json").read_text())


def builtin_path(name: str) -> Path | None:
    """The file of the built-in family `name` (None: no such built-in)."""
    path = Path(str(resources.files("sgmorph.morphology").joinpath("families", f"{name}.json")))
    return path if path.is_file() else None


def search_path(name: str) -> Path | None:
    """The file of the family `name` on $SGMORPH_FAMILY_PATH, else of the built-in one (None: neither)."""
    for folder in filter(None, os.environ.get("SGMORPH_FAMILY_PATH", "").split(os.pathsep)):
        path = Path(folder) / f"{name}.json"
        if path.is_file():
            return path
    return builtin_path(name)


def _read_spec(path: Path) -> dict[str, Any]:
    spec = read_json(path, "family file", SpecError)
    if not _is_builtin(path):  # the package's own files are checked against the schema by the tests
        _check_schema(spec, str(path))
    return spec


def _is_builtin(path: Path) -> bool:
    """Whether `path` is one of the built-in family files shipped with the package."""
    own = builtin_path(path.stem) if path.stem in BUILTIN_FAMILIES else None
    return own is not None and path.resolve() == own.resolve()


def _check_schema(spec: Any, where: str) -> None:
    import jsonschema  # only user files are checked: a command on the built-in families starts without it

    errors = sorted(jsonschema.Draft202012Validator(_schema()).iter_errors(spec), key=lambda e: list(e.path))
    if errors:
        err = errors[0]
        field = "/".join(str(p) for p in err.path) or "(top level)"
        raise SpecError(f"{where}: {field}: {err.message}")


def _resolve(spec: dict[str, Any], path: Path, chain: tuple[str, ...] = ()) -> dict[str, Any]:
    """Apply `extends`: settings of the named family, overridden by this file's."""
    if "extends" not in spec:
        missing = [k for k in ("torso", "limb", "motor", "params", "morphologies") if k not in spec]
        if missing:
            raise SpecError(f"{path}: missing {', '.join(missing)} (and no 'extends')")
        return spec
    parent_name = spec["extends"]
    if parent_name in chain + (spec["name"],):
        raise SpecError(f"{path}: 'extends' forms a cycle through {parent_name!r}")
    parent_path = search_path(parent_name)
    if parent_path is None:
        raise SpecError(f"{path}: extends unknown family {parent_name!r}")
    base = copy.deepcopy(_resolve(_read_spec(parent_path), parent_path, chain + (spec["name"],)))
    for key in SETTINGS:
        if key in spec:
            base[key] = spec[key]
    base["name"] = spec["name"]
    base["description"] = spec.get("description", base.get("description", ""))
    return base


def _build_morphology(spec: dict[str, Any], entry: dict[str, Any], path: Path) -> Morphology:
    names = [n["name"] for n in entry["nodes"]]
    where = f"{path}: morphology {entry['id']!r}"
    if len(set(names)) != len(names):
        raise SpecError(f"{where}: node names must be unique")
    parents: list[int] = []
    for k, node in enumerate(entry["nodes"]):
        if node["parent"] == "torso":
            parents.append(TORSO)
        elif node["parent"] in names[:k]:
            parents.append(names.index(node["parent"]))
            if float(node.get("mount", 0.0)) != 0.0:  # the builder puts a child joint at its parent limb's end
                raise SpecError(f"{where}: node {node['name']!r}: mount places a joint along the torso, but this one "
                                f"sits at the end of {node['parent']!r}'s limb; leave mount out")
        else:
            raise SpecError(
                f"{where}: node {node['name']!r}: parent {node['parent']!r} must be 'torso' or an earlier node"
            )
    params = tuple(Param(p["name"], float(p["low"]), float(p["high"]), p.get("unit", "")) for p in spec["params"])
    for p in params:
        if not p.low < p.high:
            raise SpecError(f"{path}: params: {p.name}: low must be below high")
        if p.name == "length" and p.low <= 0:
            raise SpecError(f"{path}: params: length: low must be positive")
    if len({p.name for p in params}) != len(params):
        raise SpecError(f"{path}: params: names must be unique")
    node_specs = tuple(
        NodeSpec(
            name=n["name"],
            parent=n["parent"],
            mount=float(n.get("mount", 0.0)),
            lateral=float(n.get("lateral", 0.0)),
            rest_angle=float(n.get("rest_angle", 0.0)),
        )
        for n in entry["nodes"]
    )
    return Morphology(
        family=spec["name"],
        id=entry["id"],
        description=entry.get("description", ""),
        graph=MorphGraph(
            tuple(names),
            tuple(parents),
            tuple(n.mount for n in node_specs),
            tuple(n.lateral for n in node_specs),
            tuple(n.rest_angle for n in node_specs),
        ),
        design_space=DesignSpace(tuple(names), params),
        node_specs=node_specs,
        torso=dict(spec["torso"]),
        limb={"friction": 0.8, **spec["limb"]},
        motor=dict(spec["motor"]),
        terrain=dict(spec.get("terrain", {"type": "flat"})),
        termination={"max_abs_pitch": 1.25, **spec.get("termination", {})},
        family_spec=spec,
    )


def _build_family(spec: dict[str, Any], path: Path) -> Family:
    ids = [m["id"] for m in spec["morphologies"]]
    if len(set(ids)) != len(ids):
        raise SpecError(f"{path}: morphologies: ids must be unique")
    morphs = tuple(_build_morphology(spec, m, path) for m in spec["morphologies"])
    return Family(spec["name"], spec.get("description", ""), str(path), morphs)


def load_family_file(path: str | Path) -> Family:
    """Load and validate one family file; raise SpecError naming the file and field."""
    path = Path(path)
    return _build_family(_resolve(_read_spec(path), path), path)


def family_from_spec(spec: Any, source: str) -> Family:
    """A family from a spec already loaded (Morphology.family_spec, as a store keeps it);
    `source` says where it came from in errors."""
    _check_schema(spec, source)
    return _build_family(_resolve(spec, Path(source)), Path(source))


def is_family_path(name_or_path: str) -> bool:
    """Whether --env names a family file rather than a family."""
    return name_or_path.endswith(".json") or os.sep in name_or_path


def load_family(name_or_path: str) -> Family:
    """A family by name (built-in or on $SGMORPH_FAMILY_PATH) or by the path of its JSON file."""
    if is_family_path(name_or_path):
        return load_family_file(name_or_path)
    path = search_path(name_or_path)
    if path is None:
        raise UnknownMorphologyError(
            f"unknown family {name_or_path!r} (known: {', '.join(family_names())}; "
            "or give the path of a family .json file)"
        )
    return load_family_file(path)


def family_names() -> list[str]:
    """Built-in families, then those found on $SGMORPH_FAMILY_PATH."""
    names = list(BUILTIN_FAMILIES)
    for folder in filter(None, os.environ.get("SGMORPH_FAMILY_PATH", "").split(os.pathsep)):
        for path in sorted(Path(folder).glob("*.json")):
            if path.stem not in names:
                names.append(path.stem)
    return names


def get_morphology(family: str, morphology_id: str) -> Morphology:
    """Shortcut: load_family(family).morphology(morphology_id)."""
    return load_family(family).morphology(morphology_id)

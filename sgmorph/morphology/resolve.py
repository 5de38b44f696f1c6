"""Which family `--env` means: the one place every command resolves it (docs/robots.md).

`--env` is a family's name or the path of its .json file. A name is looked up among the
built-in families, then on $SGMORPH_FAMILY_PATH, then in the store: every morphology the
store holds carries its family's whole spec (Morphology.family_spec, in the `spec` column
of the `morphologies` table), so once a family has been collected or imported from a file,
the store knows it by name. A path gives the family of the file, under the name its spec
gives; that name is the family's key in the store. Whichever way it was found, a family
with a body (Morphology.identity) that differs from the one the store holds under the same
name and id is refused, and so is a file that takes a built-in family's name and changes
one of its bodies.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol

from sgmorph.errors import SpecError, UnknownMorphologyError
from sgmorph.morphology.graph import Morphology, body_conflict, identity_difference, legacy_identity
from sgmorph.morphology.spec import (
    BUILTIN_FAMILIES,
    Family,
    builtin_path,
    family_from_spec,
    family_names,
    is_family_path,
    load_family_file,
    search_path,
)


class FamilyStore(Protocol):
    """What the resolution reads of a store (sgmorph.store.Store has it)."""

    root: Path

    def morphology_rows(self, family: str | None = None) -> list[dict[str, Any]]:
        """Rows of the morphologies table (family, morphology, nodes, parents, design_names,
        design_low, design_high, spec), newest first."""
        ...


def find_family(name_or_path: str, store: FamilyStore | None = None) -> Family:
    """The family `--env` names (a name or the path of a family .json), found as the module
    docstring says; SpecError if it differs from what `store` holds under its name,
    UnknownMorphologyError if nothing knows the name."""
    if is_family_path(name_or_path):
        family: Family | None = load_family_file(name_or_path)
    else:
        path = search_path(name_or_path)
        family = load_family_file(path) if path is not None else None
    rows = store.morphology_rows(family.name if family else name_or_path) if store is not None else []
    if family is None:
        if not rows:
            stored = sorted({r["family"] for r in store.morphology_rows()}) if store is not None else []
            known = [*family_names(), *(n for n in stored if n not in family_names())]
            raise UnknownMorphologyError(
                f"unknown family {name_or_path!r} (known: {', '.join(known)}; "
                "or give the path of a family .json file)"
            )
        family = stored_family(name_or_path, rows, str(store.root))  # type: ignore[union-attr]  # rows imply a store
    check_builtin(family)
    check_stored(family, rows, str(store.root) if store is not None else "")
    return family


def check_builtin(family: Family) -> None:
    """SpecError if `family` takes a built-in family's name from another file and is not the
    built-in graph for graph: it adds, lacks or changes a graph (it would be stored as the
    built-in robot, and the built-in would not know its graphs)."""
    path = builtin_path(family.name) if family.name in BUILTIN_FAMILIES else None
    if path is None or Path(family.source).resolve() == path.resolve():
        return
    shipped = {m.id: m for m in load_family_file(path).morphologies}
    for mine in family.morphologies:
        if mine.id not in shipped:
            raise SpecError(builtin_extended(family.name, family.source, f"adds the graph {mine.id!r} to"))
        difference = identity_difference(shipped[mine.id].identity(), mine.identity())
        if difference is not None:
            raise SpecError(body_conflict(family.name, mine.id, difference, f"sgmorph's built-in {family.name}"))
    missing = sorted(set(shipped) - {m.id for m in family.morphologies})
    if missing:
        raise SpecError(builtin_extended(family.name, family.source, f"lacks the graph {missing[0]!r} of"))


def builtin_extended(name: str, where: str, change: str) -> str:
    """The one-line refusal of a family that keeps a built-in's name but not its graphs."""
    return (f"{where}: family {name!r} {change} sgmorph's built-in {name}; a family that adds, "
            "removes or changes graphs needs a new name (\"name\" in its file)")


def stored_identity(row: dict[str, Any]) -> dict[str, Any] | None:
    """The identity of the body a morphologies row was stored with: the one its spec records,
    else the one its family spec gives (stores written before identities), else None (stores
    written before family specs too: only their graph and design space are known). An identity
    recorded before the simulator constants joined it, or made from the family spec, gets the
    constants sgmorph simulated with until then (legacy_identity)."""
    try:
        spec = json.loads(row["spec"])
    except (TypeError, ValueError):
        return None
    if isinstance(spec.get("identity"), dict):
        stored = dict(spec["identity"])
        return stored if any(k.startswith("simulator.") for k in stored) else legacy_identity(stored)
    family_spec = spec.get("family_spec")
    if not family_spec:
        return None
    try:
        return legacy_identity(family_from_spec(family_spec, "stored family").morphology(row["morphology"]).identity())
    except (SpecError, UnknownMorphologyError):
        return None


def _layout(nodes: Any, parents: Any, names: Any, low: Any, high: Any) -> dict[str, Any]:
    return {"nodes": list(nodes), "parents": [int(p) for p in parents], "design_names": list(names),
            "design_low": [float(v) for v in low], "design_high": [float(v) for v in high]}


def body_difference(row: dict[str, Any], morphology: Morphology) -> tuple[str, Any, Any] | None:
    """(field, stored value, value of `morphology`) of the first field in which a stored
    morphologies row's body differs from `morphology`, else None. A row without an identity
    (see stored_identity) is compared by its graph and design space only."""
    stored = stored_identity(row)
    if stored is not None:
        return identity_difference(stored, morphology.identity())
    space = morphology.design_space
    return identity_difference(
        _layout(row["nodes"], row["parents"], row["design_names"], row["design_low"], row["design_high"]),
        _layout(morphology.graph.nodes, morphology.graph.parents, space.names, space.low, space.high))


def stored_family(name: str, rows: list[dict[str, Any]], root: str) -> Family:
    """The family `name` as the store's morphologies rows (newest first) hold it: the newest
    spec, plus any stored graph that spec lacks from the older spec that has it (a family file
    that gained a graph between two collects)."""
    specs: dict[str, Any] = {}
    for row in rows:
        spec = json.loads(row["spec"]).get("family_spec")
        if spec:
            specs.setdefault(json.dumps(spec, sort_keys=True), spec)
    if not specs:
        raise SpecError(
            f"the store {root} holds family {name!r} without its spec (written by an older sgmorph); "
            "give --env the path of its .json file"
        )
    families = [family_from_spec(spec, f"{root}: family {name!r}") for spec in specs.values()]
    newest = families[0]
    stored_ids = {row["morphology"] for row in rows} - {m.id for m in newest.morphologies}
    extra: dict[str, Morphology] = {}  # each stored graph the newest spec lacks, from the newest older spec with it
    for fam in families[1:]:
        for m in fam.morphologies:
            if m.id in stored_ids:
                extra.setdefault(m.id, m)
    return Family(newest.name, newest.description, f"{root} (stored)", newest.morphologies + tuple(extra.values()))


def row_difference(old: dict[str, Any], new: dict[str, Any]) -> tuple[str, Any, Any] | None:
    """(field, old value, new value) of the first field in which the bodies of two stored
    morphologies rows differ (two stores' rows for one id, say), else None; by their graph and
    design space only where either has no identity (see stored_identity)."""
    a, b = stored_identity(old), stored_identity(new)
    if a is not None and b is not None:
        return identity_difference(a, b)
    return identity_difference(
        _layout(old["nodes"], old["parents"], old["design_names"], old["design_low"], old["design_high"]),
        _layout(new["nodes"], new["parents"], new["design_names"], new["design_low"], new["design_high"]))


def check_stored(family: Family, rows: list[dict[str, Any]], root: str) -> None:
    """SpecError if a body of `family` differs from the one the store holds under its id (what
    a store refuses to mix, see Store.write_episodes), or from a graph of a family spec the
    store holds under its name (graphs without episodes too: the store keeps one spec per
    family), naming the first field that differs."""
    mine = {m.id: m for m in family.morphologies}
    for row in rows:
        if row["morphology"] in mine:
            difference = body_difference(row, mine[row["morphology"]])
            if difference is not None:
                raise SpecError(body_conflict(family.name, row["morphology"], difference, f"the store {root}"))
        for graph, identity in spec_identities(row.get("spec")).items():
            if graph in mine:
                difference = identity_difference(identity, mine[graph].identity())
                if difference is not None:
                    raise SpecError(body_conflict(family.name, graph, difference, f"the store {root}"))


def spec_identities(spec_json: Any) -> dict[str, dict[str, Any]]:
    """{graph id: identity} of every graph of the family spec a morphologies row's `spec` JSON
    carries ({} for a row without one, or one this sgmorph cannot read)."""
    return dict(_spec_identities(spec_json)) if isinstance(spec_json, str) else {}


@lru_cache(maxsize=256)
def _spec_identities(spec_json: str) -> tuple[tuple[str, dict[str, Any]], ...]:
    try:
        family_spec = json.loads(spec_json).get("family_spec")
        if not family_spec:
            return ()
        family = family_from_spec(family_spec, "stored family")
    except (ValueError, AttributeError, SpecError, UnknownMorphologyError):
        return ()
    return tuple((m.id, m.identity()) for m in family.morphologies)

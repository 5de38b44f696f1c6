"""Which family `--env` means: the one place every command resolves it (docs/robots.md).

`--env` is a family's name or the path of its .json file. A name is looked up among the
built-in families, then on $SGMORPH_FAMILY_PATH, then in the store: every morphology the
store holds carries its family's whole spec (Morphology.family_spec, in the `spec` column
of the `morphologies` table), so once a family has been collected or imported from a file,
the store knows it by name. A path gives the family of the file, under the name its spec
gives; that name is the family's key in the store. Whichever way it was found, a family
whose graphs differ from those the store holds under the same name and id is refused.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Protocol

from sgmorph.errors import SpecError, UnknownMorphologyError
from sgmorph.morphology.graph import Morphology
from sgmorph.morphology.spec import Family, family_from_spec, family_names, is_family_path, load_family_file, search_path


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
    check_stored(family, rows, str(store.root) if store is not None else "")
    return family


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


def check_stored(family: Family, rows: list[dict[str, Any]], root: str) -> None:
    """SpecError if a graph of `family` differs from the one the store holds under its id
    (what a store refuses to mix, see Store.write_episodes)."""
    for row in rows:
        mine = next((m for m in family.morphologies if m.id == row["morphology"]), None)
        if mine is None:
            continue
        space = mine.design_space
        if (list(row["nodes"]), [int(p) for p in row["parents"]], list(row["design_names"]),
                [float(v) for v in row["design_low"]], [float(v) for v in row["design_high"]]) != (
                list(mine.graph.nodes), list(mine.graph.parents), space.names, space.low.tolist(), space.high.tolist()):
            raise SpecError(
                f"{family.source}: morphology {mine.id!r} differs from the {family.name}/{mine.id} the store {root} "
                "holds (graph or design space); give the changed morphology a new id"
            )

"""One family spec per store (docs/store.md, "Body identity"): every body the morphologies files
of one or more stores vouch for under a family and graph id must be the same body.

A morphologies file vouches for its own graph (the identity recorded when its episodes were
written) and for every graph of the family spec it carries, graphs without episodes too: any
of those specs may be the one a command later reads the family with. A built-in family's name
vouches for the built-in's graphs, and no stored spec under that name may add one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sgmorph.morphology.graph import body_conflict, identity_difference
from sgmorph.morphology.resolve import builtin_extended, row_difference, spec_identities, stored_identity
from sgmorph.morphology.spec import BUILTIN_FAMILIES, builtin_path, load_family_file
from sgmorph.store.files import DamagedFileError, read_parquet
from sgmorph.store.listing import Listing


@dataclass(frozen=True)
class Source:
    """Morphologies rows of one place: `prefix` starts its problems, `where` names it in others'."""

    prefix: str
    where: str
    rows: list[dict[str, Any]]


@dataclass(frozen=True)
class _Claim:
    identity: dict[str, Any] | None
    row: dict[str, Any] | None  # a stored row, compared by graph and design space where an identity is missing
    where: str


def _difference(old: _Claim, new: _Claim) -> tuple[str, Any, Any] | None:
    if old.row is not None and new.row is not None:
        return row_difference(old.row, new.row)
    if old.identity is not None and new.identity is not None:
        return identity_difference(old.identity, new.identity)
    return None


def morphology_rows(listing: Listing) -> list[tuple[Path, dict[str, Any]]]:
    """(file, row with family and morphology) of every readable morphologies file of a listing."""
    out = []
    for key in sorted(listing.partitions):
        for path in listing.partitions[key].morphology_files:
            try:
                row = read_parquet(path).to_pylist()[0]
            except (DamagedFileError, IndexError):
                continue  # damage is reported (or refused) by the file checks
            out.append((path, {**row, "family": key[0], "morphology": key[1]}))
    return out


def listing_source(listing: Listing) -> Source:
    """A store's rows as merge compares them: problems start with the store's root."""
    return Source(str(listing.root), f"the store {listing.root}", [row for _, row in morphology_rows(listing)])


def spec_problems(sources: list[Source]) -> list[str]:
    """One line per body that differs from the first one vouched for under its family and graph
    id (the built-in's first, then the sources in order), in the words of a refused write, and
    per stored spec that adds a graph to a built-in family's name."""
    claims: dict[tuple[str, str], _Claim] = {}
    problems: list[str] = []
    builtins: dict[str, set[str]] = {}
    for source in sources:
        for row in source.rows:
            family = str(row["family"])
            if family in BUILTIN_FAMILIES and family not in builtins:
                builtins[family] = _claim_builtin(family, claims)
            own = _Claim(stored_identity(row), row, source.where)
            found = [(str(row["morphology"]), own), *((g, _Claim(i, None, source.where))
                                                      for g, i in spec_identities(row.get("spec")).items())]
            for graph, claim in found:
                if family in builtins and graph not in builtins[family]:
                    line = f"{source.prefix}: " + builtin_extended(family, f"the spec of {family}/{row['morphology']}",
                                                                    f"adds the graph {graph!r} to")
                    if line not in problems:
                        problems.append(line)
                    continue
                first = claims.setdefault((family, graph), claim)
                difference = _difference(first, claim)
                if difference is not None:
                    line = f"{source.prefix}: " + body_conflict(family, graph, difference, first.where)
                    if line not in problems:
                        problems.append(line)
    return problems


def _claim_builtin(family: str, claims: dict[tuple[str, str], _Claim]) -> set[str]:
    """Claim the graphs of the built-in `family` first; return their ids."""
    shipped = load_family_file(builtin_path(family))  # type: ignore[arg-type]  # a built-in's file exists
    for m in shipped.morphologies:
        claims.setdefault((family, m.id), _Claim(m.identity(), None, f"sgmorph's built-in {family}"))
    return {m.id for m in shipped.morphologies}

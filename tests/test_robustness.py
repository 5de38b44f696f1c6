"""Robustness by property: family JSON files and mapping YAML files edited at
random (a key or item dropped, a value retyped, a number out of range, an unknown key) are
refused by `collect` and `import` with one line, exit 1, no traceback and the store unchanged;
an edit that leaves the file valid is run as usual."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from sgmorph.morphology.spec import builtin_path
from sgmorph_cli.app import app
from tests.test_store_identity import tree

DATASETS = Path(__file__).resolve().parent.parent / "datasets"
SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
OTHER_TYPES: list[Any] = ["text", 7, -2.5, True, None, [1, "a"], {"k": 1}]
OUT_OF_RANGE = [-1e9, -1.0, 0, 1e9, 1e308]


def paths(tree_: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (tuple of keys and indices) to a node of a JSON-like tree, the root first."""
    out = [prefix]
    if isinstance(tree_, dict):
        for k, v in tree_.items():
            out += paths(v, prefix + (k,))
    elif isinstance(tree_, list):
        for i, v in enumerate(tree_):
            out += paths(v, prefix + (i,))
    return out


def get(tree_: Any, path: tuple) -> Any:
    for key in path:
        tree_ = tree_[key]
    return tree_


@st.composite
def edits(draw: st.DrawFn, original: Any) -> tuple[str, Any]:
    """(kind of edit, the edited tree): drop, retype, out-of-range or unknown key."""
    spec = json.loads(json.dumps(original))
    kind = draw(st.sampled_from(["drop", "retype", "out_of_range", "unknown_key"]))
    nodes = paths(spec)
    if kind == "unknown_key":
        dicts = [p for p in nodes if isinstance(get(spec, p), dict)]
        path = draw(st.sampled_from(dicts))
        get(spec, path)[draw(st.sampled_from(["colour", "zz_unknown", "Mass"]))] = draw(st.sampled_from(OTHER_TYPES))
        return f"unknown key under {path}", spec
    if kind == "out_of_range":
        numbers = [p for p in nodes if p and isinstance(get(spec, p), (int, float)) and not isinstance(get(spec, p), bool)]
        path = draw(st.sampled_from(numbers))
    else:
        path = draw(st.sampled_from([p for p in nodes if p]))
    parent, key = get(spec, path[:-1]), path[-1]
    if kind == "drop":
        del parent[key]
    elif kind == "retype":
        value = parent[key]
        parent[key] = draw(st.sampled_from([v for v in OTHER_TYPES if type(v) is not type(value)]))
    else:
        parent[key] = draw(st.sampled_from(OUT_OF_RANGE))
    return f"{kind} at {path}", spec


def run_edited(root: Path, path: Path, text: str, args: list[str], what: str) -> tuple[Any, str]:
    """Write the edited file to `path`, run the command (`args`) on the store `root` and check
    that it either runs or refuses in one line, exit 1, no traceback, the store unchanged:
    the result and that line ("" when it ran)."""
    path.write_text(text)
    before = tree(root)
    result = CliRunner().invoke(app, [*args, "--store", str(root)])
    assert result.exit_code in (0, 1), (what, result.output)
    assert "Traceback" not in result.output, (what, result.output)
    if result.exit_code == 0:
        return result, ""
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1, (what, result.output)
    assert tree(root) == before, what
    return result, lines[0]


def made_store(folder: Path, args: list[str]) -> Path:
    """The store `folder`/store after one successful run of the command `args`."""
    root = folder / "store"
    result = CliRunner().invoke(app, [*args, "--store", str(root)])
    assert result.exit_code == 0, result.output
    return root


def collect_args(family: Path) -> list[str]:
    return ["collect", "--env", str(family), "--morphology", "cr3", "--episodes", "1", "--max-steps", "2"]


def import_args(mapping: Path) -> list[str]:
    return ["import", str(DATASETS / "hc3b-run.csv"), "--mapping", str(mapping)]


FAMILY = json.loads(builtin_path("crawler").read_text())  # type: ignore[union-attr]


@pytest.fixture(scope="module")
def family_store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A store that holds crawler/cr3, collected from the family file that the test then edits."""
    path = tmp_path_factory.mktemp("family") / "fam.json"
    path.write_text(json.dumps(FAMILY))
    return made_store(path.parent, collect_args(path)), path


@SETTINGS
@given(edit=edits(FAMILY))
def test_an_edited_family_file_is_one_line_exit_1_and_nothing_written(family_store: tuple[Path, Path],
                                                                       edit: tuple[str, Any]) -> None:
    (root, path), (what, spec) = family_store, edit
    files_before = len(tree(root))
    result, line = run_edited(root, path, json.dumps(spec), collect_args(path), what)
    if what.startswith("unknown key"):
        assert result.exit_code == 1 and str(path) in line, (what, line)
    if result.exit_code == 0:  # a valid edit: the same body (a default spelled out, say) or an other graph removed
        assert len(tree(root)) > files_before


MAPPING = yaml.safe_load((DATASETS / "csv.mapping.yaml").read_text())


@pytest.fixture(scope="module")
def import_store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A store that holds the import of hc3b-run.csv (a valid edit is then refused as already
    imported), and the path of the edited mapping."""
    folder = tmp_path_factory.mktemp("mapping")
    return made_store(folder, import_args(DATASETS / "csv.mapping.yaml")), folder / "edited.mapping.yaml"


@SETTINGS
@given(edit=edits(MAPPING))
def test_an_edited_mapping_file_is_one_line_exit_1_and_nothing_written(import_store: tuple[Path, Path],
                                                                        edit: tuple[str, Any]) -> None:
    (root, path), (what, spec) = import_store, edit
    result, line = run_edited(root, path, yaml.safe_dump(spec), import_args(path), what)
    assert result.exit_code == 1, (what, result.output)  # valid or not, the recording is in the store already
    if what == "unknown key under ()":
        assert str(path) in line and "already imported" not in line, (what, line)

"""Morphology graphs, design spaces and family files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgmorph.errors import DesignError, SpecError, UnknownMorphologyError
from sgmorph.morphology.spec import BUILTIN_FAMILIES
from sgmorph.morphology import TORSO, MorphGraph, design_id, family_names, get_morphology, load_family

PAPER_COUNTS = {"halfcheetah": (7, 2, 6), "crawler": (5, 3, 6), "multiped": (5, 4, 6), "multiped-stairs": (5, 4, 6)}


@pytest.mark.parametrize("family", list(PAPER_COUNTS))
def test_builtin_families_match_the_paper(family: str) -> None:
    fam = load_family(family)
    count, lo, hi = PAPER_COUNTS[family]
    dofs = [m.dof for m in fam.morphologies]
    assert len(fam.morphologies) == count
    assert min(dofs) == lo and max(dofs) == hi
    params = {p.name: (p.low, p.high) for p in fam.morphologies[0].design_space.params}
    assert params["length"] == (0.2, 0.6)
    if family != "halfcheetah":
        assert params["orientation"] == (-1.0, 1.0)
    assert fam.morphologies[0].motor["max_torque"] == (65.0 if family == "halfcheetah" else 30.0)


def test_multiped_legs_and_stairs_terrain() -> None:
    legs = {m.id: sum(p == TORSO for p in m.graph.parents) for m in load_family("multiped").morphologies}
    assert sorted(set(legs.values())) == [2, 3, 4]
    stairs = load_family("multiped-stairs")
    assert [m.id for m in stairs.morphologies] == list(legs)
    assert all(m.terrain["type"] == "stairs" for m in stairs.morphologies)


def test_edges_have_both_directions() -> None:
    g = MorphGraph(("a", "b", "c"), (TORSO, 0, TORSO))
    edge_index, features = g.edges()
    pairs = {(int(s), int(d)): float(e) for s, d, e in zip(edge_index[0], edge_index[1], features[:, 0])}
    assert pairs[(0, 1)] == 1.0 and pairs[(1, 0)] == -1.0
    assert pairs[(0, 2)] == 0.0 and pairs[(2, 0)] == 0.0
    assert len(pairs) == 4


def test_cyclic_graph_is_rejected() -> None:
    with pytest.raises(ValueError, match="cycle"):
        MorphGraph(("a", "b"), (1, 0))


@st.composite
def tree_and_permutation(draw: st.DrawFn) -> tuple[MorphGraph, list[int]]:
    n = draw(st.integers(1, 8))
    parents = tuple(TORSO if i == 0 else draw(st.integers(-1, i - 1)) for i in range(n))
    mounts = tuple(draw(st.floats(-1, 1)) for _ in range(n))
    return MorphGraph(tuple(f"n{i}" for i in range(n)), parents, mounts), draw(st.permutations(range(n)))


@given(tree_and_permutation())
@settings(max_examples=60, deadline=None)
def test_relabelled_graph_has_the_same_edges(case: tuple[MorphGraph, list[int]]) -> None:
    graph, order = case
    relabelled = graph.permuted(order)

    def named_edges(g: MorphGraph) -> set[tuple[str, str, tuple[float, ...]]]:
        ei, features = g.edges()
        return {(g.nodes[s], g.nodes[t], tuple(f.tolist())) for s, t, f in zip(ei[0], ei[1], features)}

    assert named_edges(relabelled) == named_edges(graph)
    np.testing.assert_array_equal(relabelled.body_features(), graph.body_features()[order])
    assert [relabelled.depth(k) for k in range(graph.num_nodes)] == [graph.depth(i) for i in order]


@given(st.integers(0, 2**31 - 1))
@settings(max_examples=30, deadline=None)
def test_normalise_round_trip_and_sampling_in_bounds(seed: int) -> None:
    space = get_morphology("crawler", "cr5b").design_space
    x = space.sample(seed=seed)
    assert np.all(x >= space.low) and np.all(x <= space.high)
    u = space.normalise(x)
    assert np.all(np.abs(u) <= 1 + 1e-12)
    np.testing.assert_allclose(space.denormalise(u), x)
    assert space.node_features(x).shape == (5, 2)
    np.testing.assert_array_equal(space.sample(seed=seed), x)


def test_design_validation_errors() -> None:
    m = get_morphology("halfcheetah", "hc2")
    with pytest.raises(DesignError, match="needs 2"):
        m.validate_design([0.3])
    with pytest.raises(DesignError, match="bthigh.length=0.9 is outside"):
        m.validate_design([0.9, 0.3])
    assert design_id([0.3, 0.4]) == design_id(np.array([0.3, 0.4]) + 1e-9)
    assert design_id([0.3, 0.4]) != design_id([0.4, 0.3])


def test_unknown_family_and_morphology() -> None:
    with pytest.raises(UnknownMorphologyError, match="unknown family 'walker'"):
        load_family("walker")
    with pytest.raises(UnknownMorphologyError, match="no morphology 'hc9'"):
        get_morphology("halfcheetah", "hc9")


USER_FAMILY = {
    "schema_version": "1.0",
    "name": "labdog",
    "description": "our lab's planar dog",
    "torso": {"length": 0.8, "radius": 0.05, "mass": 4.0},
    "limb": {"radius": 0.03, "density": 3.0},
    "motor": {"max_torque": 20.0, "range": 0.5, "damping": 2.0, "stiffness": 50.0},
    "params": [{"name": "length", "low": 0.1, "high": 0.3}],
    "morphologies": [
        {
            "id": "dog4",
            "nodes": [
                {"name": "hip_b", "parent": "torso", "mount": -1.0},
                {"name": "knee_b", "parent": "hip_b"},
                {"name": "hip_f", "parent": "torso", "mount": 1.0},
                {"name": "knee_f", "parent": "hip_f"},
            ],
        }
    ],
}


def write_family(folder: Path, spec: dict) -> Path:
    path = folder / f"{spec.get('name', 'bad')}.json"
    path.write_text(json.dumps(spec))
    return path


def test_user_family_from_file_and_search_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_family(tmp_path, USER_FAMILY)
    fam = load_family(str(path))
    m = fam.morphology("dog4")
    assert m.graph.parents == (TORSO, 0, TORSO, 2)
    assert m.design_space.names[1] == "knee_b.length"
    monkeypatch.setenv("SGMORPH_FAMILY_PATH", str(tmp_path))
    assert "labdog" in family_names()
    assert get_morphology("labdog", "dog4").motor["max_torque"] == 20.0


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda s: s.pop("motor"), "missing motor"),
        (lambda s: s["params"][0].update(low="short"), "params/0/low"),
        (lambda s: s["morphologies"][0]["nodes"][1].update(parent="tail"), "parent 'tail'"),
        (lambda s: s["params"].append({"name": "length", "low": 0.1, "high": 0.2}), "names must be unique"),
        (lambda s: s.update(colour="red"), "Additional properties"),
    ],
)
def test_malformed_family_files(tmp_path: Path, change, message: str) -> None:
    spec = json.loads(json.dumps(USER_FAMILY))
    change(spec)
    path = write_family(tmp_path, spec)
    with pytest.raises(SpecError, match=message) as err:
        load_family(str(path))
    assert str(path) in str(err.value)
    assert "\n" not in str(err.value)


def test_invalid_json_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{"schema_version": "1.0",\n "name": }')
    with pytest.raises(SpecError, match="line 2"):
        load_family(str(path))


def test_to_dgl_is_optional() -> None:
    m = get_morphology("halfcheetah", "hc4")
    try:
        import dgl  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pip install dgl"):
            m.to_dgl()
    else:  # pragma: no cover - DGL is not installed by the set-up
        g = m.to_dgl()
        assert g.num_nodes() == 4 and g.num_edges() == len(m.graph.edges()[1])


@pytest.mark.parametrize("name", BUILTIN_FAMILIES)
def test_the_built_in_family_files_meet_the_schema(name: str) -> None:
    """Loading skips the schema check for the package's own files (a command starts without
    jsonschema); this is where they are checked."""
    from sgmorph.morphology.spec import _check_schema, builtin_path

    path = builtin_path(name)
    spec = json.loads(path.read_text())
    _check_schema(spec, str(path))
    with pytest.raises(SpecError):
        _check_schema({**spec, "schema_version": 1}, str(path))

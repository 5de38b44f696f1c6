"""Body identity: a changed body under an id the store holds is refused with
one line naming the family, the id and the first field that differs, and the store is left
byte-identical; stores written before identities are read and written as they were."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from typer.testing import CliRunner

from sgmorph.errors import StoreError
from sgmorph.morphology import load_family_file
from sgmorph.store import Episode, Store, validate
from sgmorph.store.files import read_parquet, write_parquet_atomic
from sgmorph_cli.app import app

HALFCHEETAH = Path(__file__).resolve().parent.parent / "sgmorph" / "morphology" / "families" / "halfcheetah.json"


def tree(root: Path) -> dict[str, bytes]:
    """Every file under `root` with its bytes."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def family_copy(folder: Path, name: str, change: Callable[[dict[str, Any]], None] | None = None) -> Path:
    spec = json.loads(HALFCHEETAH.read_text())
    spec["name"] = name
    if change is not None:
        change(spec)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.json"
    path.write_text(json.dumps(spec))
    return path


def hc4_node(spec: dict[str, Any], node: str) -> dict[str, Any]:
    entry = next(m for m in spec["morphologies"] if m["id"] == "hc4")
    return next(n for n in entry["nodes"] if n["name"] == node)


def move_front_leg(spec: dict[str, Any]) -> None:
    hc4_node(spec, "fthigh")["mount"] = 0.3


def collect(env: str, root: Path, code: int = 0) -> str:
    result = CliRunner().invoke(app, ["collect", "--env", env, "--morphology", "hc4", "--episodes", "1",
                                      "--max-steps", "5", "--seed", "0", "--store", str(root)])
    assert result.exit_code == code, result.output
    return result.output


def one_line_refusal(output: str, *parts: str) -> None:
    lines = [line for line in output.strip().splitlines() if line.strip()]
    assert len(lines) == 1, output
    assert "Traceback" not in output
    for part in parts:
        assert part in lines[0], (part, lines[0])


def test_own_family_with_a_moved_leg_is_refused(tmp_path: Path) -> None:
    """Reproduction 1: my4/hc4 collected, then its front leg moved from 1.0 to 0.3."""
    root = tmp_path / "store"
    path = family_copy(tmp_path / "fam", "my4")
    collect(str(path), root)
    before = tree(root)
    family_copy(tmp_path / "fam", "my4", move_front_leg)
    out = collect(str(path), root, code=1)
    one_line_refusal(out, "my4/hc4", "fthigh.mount", "0.3", "1.0", "new id")
    assert tree(root) == before


def test_copy_under_the_builtin_name_is_refused(tmp_path: Path) -> None:
    """Reproduction 2: a copy of halfcheetah.json keeping its name, hc4's leg moved, refused
    whether the store holds the built-in halfcheetah/hc4 or not."""
    root = tmp_path / "store"
    collect("halfcheetah", root)
    before = tree(root)
    path = family_copy(tmp_path / "fam", "halfcheetah", move_front_leg)
    one_line_refusal(collect(str(path), root, code=1), "halfcheetah/hc4", "fthigh.mount", "0.3", "1.0", "new id")
    assert tree(root) == before
    empty = tmp_path / "empty"
    one_line_refusal(collect(str(path), empty, code=1), "halfcheetah/hc4", "built-in")
    assert not empty.exists() or tree(empty) == {}


def episode(num_nodes: int, steps: int = 3) -> Episode:
    rng = np.random.default_rng(0)
    return Episode(
        obs_global=rng.normal(size=(steps, 5)), obs_nodes=rng.normal(size=(steps, num_nodes, 2)),
        action=rng.uniform(-1, 1, (steps, num_nodes)), reward=rng.normal(size=steps),
        next_obs_global=rng.normal(size=(steps, 5)), next_obs_nodes=rng.normal(size=(steps, num_nodes, 2)),
        terminated=np.zeros(steps, bool), truncated=np.array([False] * (steps - 1) + [True]))


CHANGES = [
    ("motor.damping", lambda s: s["motor"].update(damping=1.0)),
    ("motor.stiffness", lambda s: s["motor"].update(stiffness=10.0)),
    ("motor.armature", lambda s: s["motor"].update(armature=0.5)),
    ("torso.mass", lambda s: s["torso"].update(mass=9.0)),
    ("limb.friction", lambda s: s["limb"].update(friction=0.2)),
    ("terrain.type", lambda s: s.update(terrain={"type": "stairs"})),
    ("termination.max_abs_pitch", lambda s: s.update(termination={"max_abs_pitch": 0.5})),
    ("bshin.rest_angle", lambda s: hc4_node(s, "bshin").update(rest_angle=0.0)),
    ("fthigh.lateral", lambda s: hc4_node(s, "fthigh").update(lateral=0.1)),
    ("params.length.high", lambda s: s["params"][0].update(high=0.7)),
]


@pytest.mark.parametrize("field, change", CHANGES, ids=[c[0] for c in CHANGES])
def test_every_physical_field_is_part_of_the_identity(tmp_path: Path, field: str, change: Callable) -> None:
    store = Store(tmp_path / "store")
    old = load_family_file(family_copy(tmp_path / "a", "lab")).morphology("hc4")
    new = load_family_file(family_copy(tmp_path / "b", "lab", change)).morphology("hc4")
    design = np.full(old.design_space.dim, 0.4)
    store.write_episodes(old, design, [episode(old.dof)])
    before = tree(store.root)
    with pytest.raises(StoreError) as err:
        store.write_episodes(new, design, [episode(new.dof)])
    assert f"lab/hc4: {field} is" in str(err.value) and "new id" in str(err.value)
    assert "\n" not in str(err.value)
    assert tree(store.root) == before


def test_spelled_out_defaults_and_descriptions_are_the_same_body(tmp_path: Path) -> None:
    store = Store(tmp_path / "store")
    old = load_family_file(family_copy(tmp_path / "a", "lab")).morphology("hc4")

    def same(spec: dict[str, Any]) -> None:
        spec["motor"]["armature"] = 0.1
        spec["limb"]["friction"] = 0.8
        spec["description"] = "reworded"
        spec["torso"]["head_angle"] = 0.3  # drawn only

    new = load_family_file(family_copy(tmp_path / "b", "lab", same)).morphology("hc4")
    design = np.full(old.design_space.dim, 0.4)
    store.write_episodes(old, design, [episode(old.dof)])
    store.write_episodes(new, design, [episode(new.dof)])
    assert len(store.query("SELECT * FROM episodes")) == 2


def legacy_store(tmp_path: Path) -> tuple[Store, Any]:
    """A store as sgmorph wrote it before identities: the morphologies file named by the hash
    of the graph and design space only, its spec without an identity."""
    store = Store(tmp_path / "store")
    m = load_family_file(family_copy(tmp_path / "a", "lab")).morphology("hc4")
    store.write_episodes(m, np.full(m.design_space.dim, 0.4), [episode(m.dof)])
    folder = store.root / "morphologies" / "family=lab" / "morphology=hc4"
    (path,) = folder.glob("m*.parquet")
    table = read_parquet(path)
    spec = json.loads(table["spec"][0].as_py())
    del spec["identity"]
    table = table.set_column(table.schema.get_field_index("spec"), "spec", [[json.dumps(spec, sort_keys=True)]])
    path.unlink()
    write_parquet_atomic(folder / "m0123456789abcdef-v1.parquet", table)
    store.refresh()
    return store, m


def test_a_store_written_before_identities_is_read_and_written_as_it_was(tmp_path: Path) -> None:
    store, m = legacy_store(tmp_path)
    store.write_episodes(m, np.full(m.design_space.dim, 0.5), [episode(m.dof)])
    assert len(list((store.root / "morphologies").rglob("*.parquet"))) == 1
    assert len(store.load_transitions("lab", "hc4")) == 6
    moved = load_family_file(family_copy(tmp_path / "b", "lab", move_front_leg)).morphology("hc4")
    with pytest.raises(StoreError, match="fthigh.mount is 0.3 here but 1.0"):
        store.write_episodes(moved, np.full(m.design_space.dim, 0.5), [episode(m.dof)])
    assert validate(store, env=str(tmp_path / "a" / "lab.json")).ok


def test_validate_reports_episodes_that_disagree_with_the_spec_read_with(tmp_path: Path) -> None:
    store = Store(tmp_path / "store")
    m = load_family_file(family_copy(tmp_path / "a", "lab")).morphology("hc4")
    store.write_episodes(m, np.full(m.design_space.dim, 0.4), [episode(m.dof)])
    assert validate(store, env=str(tmp_path / "a" / "lab.json")).ok
    moved = family_copy(tmp_path / "b", "lab", move_front_leg)
    report = validate(store, env=str(moved))
    assert not report.ok
    assert any("lab/hc4" in p and "fthigh.mount" in p for p in report.problems), report.problems
    result = CliRunner().invoke(app, ["store", "validate", "--store", str(store.root), "--env", str(moved)])
    assert result.exit_code == 1 and "fthigh.mount" in result.output


@pytest.mark.parametrize("constant, value, field", [
    ("FRAME_SKIP", 8, "simulator.time_step"), ("GRAVITY", -9.80665, "simulator.gravity"),
    ("GROUND_FRICTION", 1.0, "simulator.ground_friction")])
def test_the_simulator_constants_are_part_of_the_identity(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          constant: str, value: float, field: str) -> None:
    """A sgmorph whose simulator differs (another frame skip, gravity or ground friction) does not
    mix its episodes with the store's: the write is refused, naming the constant."""
    from sgmorph.morphology import physics

    store = Store(tmp_path / "store")
    m = load_family_file(family_copy(tmp_path / "a", "lab")).morphology("hc4")
    design = np.full(m.design_space.dim, 0.4)
    store.write_episodes(m, design, [episode(m.dof)])
    before = tree(store.root)
    monkeypatch.setattr(physics, constant, value)
    with pytest.raises(StoreError) as err:
        store.write_episodes(m, design, [episode(m.dof)])
    assert f"lab/hc4: {field} is" in str(err.value) and "new id" in str(err.value)
    assert tree(store.root) == before


def without_simulator_constants(store: Store) -> None:
    """The store's one morphologies file as sgmorph wrote it before the simulator constants
    joined the identity: its identity without them, the file named by that identity's hash."""
    from sgmorph.morphology.graph import identity_hash

    folder = store.root / "morphologies" / "family=lab" / "morphology=hc4"
    (path,) = folder.glob("m*.parquet")
    table = read_parquet(path)
    spec = json.loads(table["spec"][0].as_py())
    spec["identity"] = {k: v for k, v in spec["identity"].items() if not k.startswith("simulator.")}
    table = table.set_column(table.schema.get_field_index("spec"), "spec", [[json.dumps(spec, sort_keys=True)]])
    path.unlink()
    write_parquet_atomic(folder / f"m{identity_hash(spec['identity'])}-v1.parquet", table)
    store.refresh()


def test_a_store_written_before_the_simulator_constants_is_read_as_it_is(tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """Its bodies were simulated with the constants sgmorph always had: the same body is
    accepted (its morphologies file stays as it is), a body simulated otherwise is refused."""
    from sgmorph.morphology import physics

    store = Store(tmp_path / "store")
    m = load_family_file(family_copy(tmp_path / "a", "lab")).morphology("hc4")
    store.write_episodes(m, np.full(m.design_space.dim, 0.4), [episode(m.dof)])
    without_simulator_constants(store)
    files = sorted((store.root / "morphologies").rglob("*.parquet"))
    store.write_episodes(m, np.full(m.design_space.dim, 0.5), [episode(m.dof)])
    assert sorted((store.root / "morphologies").rglob("*.parquet")) == files
    assert len(store.load_transitions("lab", "hc4")) == 6
    assert validate(store, env=str(tmp_path / "a" / "lab.json")).ok
    monkeypatch.setattr(physics, "GRAVITY", -1.62)
    with pytest.raises(StoreError, match="simulator.gravity is -1.62 here but -9.81 in the store"):
        store.write_episodes(m, np.full(m.design_space.dim, 0.5), [episode(m.dof)])


def test_a_mount_on_a_child_node_is_refused_in_the_family_file(tmp_path: Path) -> None:
    """The builder puts a child joint at the end of its parent's limb, so a mount there would be
    a setting that changes nothing: the file is refused, naming the node."""
    path = family_copy(tmp_path / "fam", "lab", lambda s: hc4_node(s, "fshin").update(mount=0.5))
    one_line_refusal(collect(str(path), tmp_path / "store", code=1),
                     "morphology 'hc4'", "node 'fshin': mount places a joint along the torso", "leave mount out")
    assert not (tmp_path / "store").exists()

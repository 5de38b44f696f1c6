"""A family that does not ship with sgmorph: once collected from its JSON
file, every command on the store knows it by name, from the spec the store keeps."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sgmorph.collect import RandomPolicy, collect
from sgmorph.errors import SpecError, UnknownMorphologyError
from sgmorph.morphology import find_family, load_family_file
from sgmorph.store import Store
from sgmorph_cli.app import app

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CRAWLER = Path(__file__).parent.parent / "sgmorph" / "morphology" / "families" / "crawler.json"

SMALL = [
    "--set", "graph_sac.hidden_state=8", "--set", "graph_sac.message_size=8", "--set", "graph_sac.rounds=2",
    "--set", "graph_sac.output_hidden=[16]", "--set", "graph_sac.batch_per_graph=16", "--set", "sac.hidden=[16]",
]
MICRO = ["--scale", "tiny", "--graphs", "2", "--initial-episodes", "1", "--episodes-per-design", "1", "--cycles", "1",
         "--max-steps", "12", "--set", "sac.train_iters=1", "--set", "graph_sac.iters_per_episode=1",
         "--gnn-pretrain-iters", "2", "--set", "distill.iterations=2", "--set", "distill.dataset_size=32", "--particles", "3", "--pso-iters", "1", "--start-states", "2", "--checkpoint-every", "1"]


def lab_family(folder: Path, extra_graph: bool = False) -> Path:
    """A family derived from the shipped crawler: another name, other motors, its own limbs."""
    spec = json.loads(CRAWLER.read_text())
    spec.update(name="labcrawler", description="our lab's crawler")
    spec["motor"] = {**spec["motor"], "max_torque": 12.0, "range": 0.4}
    spec["morphologies"] = [
        {"id": "lc2", "nodes": [{"name": "hip", "parent": "torso", "mount": 0.9, "rest_angle": 0.3},
                                {"name": "knee", "parent": "hip", "rest_angle": -0.6}]},
        {"id": "lc3", "nodes": [{"name": "hip", "parent": "torso", "mount": 0.9},
                                {"name": "knee", "parent": "hip"}, {"name": "ankle", "parent": "knee"}]},
    ]
    if extra_graph:
        spec["morphologies"].append({"id": "lc1", "nodes": [{"name": "hip", "parent": "torso", "mount": 1.0}]})
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "labcrawler.json"
    path.write_text(json.dumps(spec))
    return path


def cli(*args: str, code: int = 0) -> object:
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == code, result.output
    return json.loads(result.stdout) if code == 0 and "--json" in args else result.output


@pytest.fixture
def lab(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The test's folder as the working directory, with lab/labcrawler.json and no family path."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("SGMORPH_FAMILY_PATH", raising=False)
    lab_family(tmp_path / "lab")
    return tmp_path


def test_the_whole_chain_knows_the_family_by_name_after_a_collect_by_path(lab: Path) -> None:
    st = ["--store", "st"]
    out = cli("collect", "--env", "lab/labcrawler.json", "--morphology", "lc2", "--episodes", "2", "--max-steps", "20",
              "--seed", "0", *st, "--json")
    assert out["family"] == "labcrawler"  # type: ignore[index]
    cli("collect", "--env", "labcrawler", "--morphology", "lc3", "--episodes", "2", "--max-steps", "20", "--seed", "1",
        *st, "--json")
    assert {(r["family"], r["morphology"]) for r in Store("st").morphologies()} == {("labcrawler", "lc2"), ("labcrawler", "lc3")}

    (listed,) = cli("envs", "--env", "labcrawler", *st, "--json")  # type: ignore[misc]
    lc2 = listed["morphologies"][0]
    assert [j["rest_angle"] for j in lc2["joints"]] == [0.3, -0.6]
    assert lc2["joints"][0]["range"] == [-0.4, 0.4] and lc2["joints"][0]["max_torque"] == 12.0
    assert "labcrawler" in {f["name"] for f in cli("envs", *st, "--json")}  # type: ignore[union-attr]

    (gen,) = cli("train-generalist", "--env", "labcrawler", "--iterations", "3", "--seed", "0", *st, "--json", *SMALL)  # type: ignore[misc]
    assert gen["family"] == "labcrawler" and gen["morphologies"] == ["lc2", "lc3"]
    rows = cli("propose", "--env", "labcrawler", "--top", "2", "--particles", "3", "--pso-iters", "1", "--start-states", "2",
               *st, "--json")
    assert [r["env"] for r in rows] == ["labcrawler"] * 2 and {r["morphology"] for r in rows} == {"lc2", "lc3"}  # type: ignore[union-attr]
    (scored,) = cli("score", "--env", "labcrawler", "--morphology", "lc2", "--design", "0.3,0.1,0.4,-0.2",
                    "--start-states", "2", *st, "--json")  # type: ignore[misc]
    assert scored["env"] == "labcrawler" and scored["model"] == gen["model_id"]
    land = cli("landscape", "--env", "labcrawler", "--morphology", "lc3", "--particles", "3", "--pso-iters", "1",
               "--resolution", "4", "--start-states", "2", "-o", "map.png", *st, "--json")
    assert land["family"] == "labcrawler" and Path("map.png").stat().st_size > 0  # type: ignore[index]
    distilled = cli("distill", "--env", "labcrawler", "--morphology", "lc2", "--design", "0.3,0.1,0.4,-0.2",
                    "--iterations", "2", "--dataset-size", "16", "--seed", "0", *st, "--json", *SMALL)
    assert distilled["family"] == "labcrawler" and distilled["generalist"] == gen["model_id"]  # type: ignore[index]

    run = cli("coadapt", "--env", "labcrawler", "--method", "sgmorph", *MICRO, "--runs", "runs", *st, "--json")
    assert run["env"] == "labcrawler" and run["designs_built"] == 5  # type: ignore[index]
    assert [p.name for p in Path("runs").iterdir()] == [run["run_id"]]  # type: ignore[index]
    assert run["run_id"].startswith("labcrawler-sgmorph-")  # type: ignore[index]
    report = cli("report", "--runs", "runs", "--out", "rep", "--json")  # reads the run's family from its store
    assert report["files"]  # type: ignore[index]

    # the path still works, and means the same family in the store
    (again,) = cli("train-generalist", "--env", "lab/labcrawler.json", "--iterations", "2", *st, "--json", *SMALL)  # type: ignore[misc]
    assert again["family"] == "labcrawler"


def test_a_coadapt_by_path_is_named_by_the_family_and_a_refused_one_leaves_no_folder(lab: Path) -> None:
    out = cli("coadapt", "--env", "lab/missing.json", *MICRO, "--runs", "runs", code=1)
    assert "lab/missing.json" in str(out) and not Path("runs").exists()
    out = cli("coadapt", "--env", "lab/labcrawler.json", *MICRO[:-4], "--graphs", "5", "--runs", "runs", code=1)
    assert "has 2 graphs" in str(out) and not Path("runs").exists()
    run = cli("coadapt", "--env", "lab/labcrawler.json", "--method", "random", *MICRO, "--runs", "runs", "--json")
    assert [p.name for p in Path("runs").iterdir()] == [run["run_id"]] and run["run_id"].startswith("labcrawler-random-")  # type: ignore[index]


def test_a_name_nothing_knows_lists_the_stored_families(lab: Path) -> None:
    store = Store("st")
    family = load_family_file("lab/labcrawler.json")
    collect(store, family.morphology("lc2"), "random", 1, RandomPolicy(2, seed=0), seed=0, max_steps=5)
    with pytest.raises(UnknownMorphologyError, match=r"unknown family 'labdog' \(known: halfcheetah.*labcrawler"):
        find_family("labdog", Store("st"))
    with pytest.raises(UnknownMorphologyError, match="unknown family 'labcrawler'"):
        find_family("labcrawler", Store("elsewhere"))
    assert "unknown family 'labdog'" in str(cli("propose", "--env", "labdog", "--store", "st", code=1))


def test_a_changed_graph_under_the_same_name_and_id_is_refused(lab: Path) -> None:
    store = Store("st")
    collect(store, load_family_file("lab/labcrawler.json").morphology("lc2"), "random", 1, RandomPolicy(2, seed=0),
            seed=0, max_steps=5)
    changed = json.loads(Path("lab/labcrawler.json").read_text())
    changed["morphologies"][0]["nodes"].append({"name": "toe", "parent": "knee"})
    Path("other").mkdir()
    Path("other/labcrawler.json").write_text(json.dumps(changed))
    with pytest.raises(SpecError, match=r"labcrawler/lc2: nodes is .* here but .* in the store st; a changed body needs a new id"):
        find_family("other/labcrawler.json", Store("st"))
    out = cli("collect", "--env", "other/labcrawler.json", "--morphology", "lc3", "--episodes", "1", "--store", "st", code=1)
    assert "a changed body needs a new id" in str(out) and len(store.morphologies()) == 1


def test_a_graph_missing_from_the_newest_stored_spec_is_kept(lab: Path, tmp_path: Path) -> None:
    store = Store("st")
    grown = load_family_file(lab_family(tmp_path / "v2", extra_graph=True))
    collect(store, grown.morphology("lc1"), "random", 1, RandomPolicy(1, seed=0), seed=0, max_steps=5)
    old = load_family_file("lab/labcrawler.json")  # the newest spec stored lacks lc1
    collect(store, old.morphology("lc2"), "random", 1, RandomPolicy(2, seed=0), seed=0, max_steps=5)
    stored = find_family("labcrawler", Store("st"))
    assert [m.id for m in stored.morphologies] == ["lc2", "lc3", "lc1"]
    assert stored.morphology("lc2").graph == old.morphology("lc2").graph
    assert stored.morphology("lc2").node_specs == old.morphology("lc2").node_specs
    assert stored.morphology("lc2").motor == {**old.morphology("lc2").motor}


def test_a_family_imported_from_its_file_is_known_by_name(lab: Path) -> None:
    from sgmorph.ingest import export
    from sgmorph.samples import simulate

    lc2 = load_family_file("lab/labcrawler.json").morphology("lc2")
    design = [0.3, 0.1, 0.4, -0.2]
    export.write_csv("run.csv", lc2, simulate(lc2, design, episodes=1, steps=20, seed=0))
    mapping = (Path(__file__).parent.parent / "datasets" / "csv.mapping.yaml").read_text()
    mapping = mapping.replace("{bthigh: bthigh_joint, bshin: bshin_joint, fthigh: fthigh_joint}", "{hip: hip_joint, knee: knee_joint}")
    mapping = mapping.replace("robot: {env: halfcheetah, morphology: hc3b, design: [0.45, 0.35, 0.4]}",
                              f"robot: {{env: lab/labcrawler.json, morphology: lc2, design: {design}}}")
    Path("m.yaml").write_text(mapping)
    out = cli("import", "run.csv", "--mapping", "m.yaml", "--store", "st", "--json")
    assert (out["family"], out["morphology"]) == ("labcrawler", "lc2")  # type: ignore[index]
    assert [m.id for m in find_family("labcrawler", Store("st")).morphologies] == ["lc2", "lc3"]
    (listed,) = cli("envs", "--env", "labcrawler", "--store", "st", "--json")  # type: ignore[misc]
    assert [m["id"] for m in listed["morphologies"]] == ["lc2", "lc3"]


def test_a_sweep_knows_the_family_by_path_and_by_the_name_its_store_holds(lab: Path) -> None:
    rows = cli("sweep", "--env", "lab/labcrawler.json", "--methods", "random", *MICRO, "--runs", "runs", "--json")
    assert [(r["run_id"], r["state"]) for r in rows] == [(p.name, "finished") for p in Path("runs").iterdir()]  # type: ignore[union-attr]
    assert rows[0]["run_id"].startswith("labcrawler-random-")  # type: ignore[index]
    cli("collect", "--env", "lab/labcrawler.json", "--morphology", "lc2", "--episodes", "1", "--max-steps", "5",
        "--store", "st", "--json")
    Path("lab/labcrawler.json").unlink()  # from now on only the store knows it
    rows = cli("sweep", "--env", "labcrawler", "--methods", "random", *MICRO, "--seeds", "1", "--runs", "runs", "--store", "st",
               "--json")
    assert rows[0]["state"] == "finished" and rows[0]["run_id"].endswith("-s1")  # type: ignore[index]

"""train-generalist, distill and collect --policy sac end to end on a real store filled by the simulator."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sgmorph.collect import RandomPolicy, collect
from sgmorph.morphology import get_morphology
from sgmorph.rl.families import train_generalists
from sgmorph.rl.models import load_generalist, load_specialist, model_folder
from sgmorph.rl.training import NoDataError
from sgmorph.store import Store
from sgmorph_cli.app import app

SMALL = [
    "--set", "graph_sac.hidden_state=8", "--set", "graph_sac.message_size=8", "--set", "graph_sac.rounds=2",
    "--set", "graph_sac.output_hidden=[16]", "--set", "graph_sac.batch_per_graph=16", "--set", "sac.hidden=[16]",
]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture
def store(tmp_path: Path) -> Path:
    root = tmp_path / "store"
    for k, mid in enumerate(("cr3", "cr4")):
        morph = get_morphology("crawler", mid)
        collect(Store(root), morph, "random", 2, RandomPolicy(morph.dof, seed=k), seed=k, max_steps=30)
    return root


def run(*args: str) -> object:
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_train_resume_distill_and_collect_with_the_specialist(store: Path) -> None:
    before = Store(store).snapshot()
    (first,) = run("train-generalist", "--env", "crawler", "--iterations", "5", "--seed", "0", "--store", str(store), "--json", *SMALL)
    st = Store(store)
    record = next(r for r in st.models() if r["model_id"] == first["model_id"])
    gen, meta = load_generalist(model_folder(st, record))
    assert meta["morphologies"] == ["cr3", "cr4"] and meta["store_snapshot"] == before
    assert meta["config"]["graph_sac"]["hidden_state"] == 8 and meta["config"]["graph_sac"]["gamma"] == 0.975

    (again,) = run("train-generalist", "--env", "crawler", "--iterations", "3", "--resume", "--store", str(store), "--json", *SMALL)
    _, meta2 = load_generalist(model_folder(Store(store), {"path": f"checkpoints/{again['model_id']}"}))
    assert meta2["parent"] == first["model_id"] and meta2["iterations_total"] == 8

    design = "0.3,0.1,0.4,-0.2,0.5,0.0,0.3,0.2"
    out = run("distill", "--env", "crawler", "--morphology", "cr4", "--design", design, "--iterations", "30",
              "--dataset-size", "40", "--seed", "1", "--store", str(store), "--json", *SMALL)
    assert out["generalist"] == again["model_id"] and out["imagined_states"] == 40
    assert (out["family"], out["morphology"]) == ("crawler", "cr4")
    st = Store(store)
    spec_record = next(r for r in st.models() if r["model_id"] == out["model_id"])
    specialist, meta3 = load_specialist(model_folder(st, spec_record))
    assert spec_record["kind"] == "specialist" and meta3["design"] == [float(v) for v in design.split(",")]

    res = run("collect", "--env", "crawler", "--morphology", "cr4", "--design", design, "--episodes", "2",
              "--max-steps", "20", "--policy", "sac", "--from-generalist", "--train-iters", "3", "--seed", "2",
              "--store", str(store), "--json")
    assert res["episodes"] == 2
    policies = Store(store).query("SELECT DISTINCT policy FROM episodes WHERE morphology = 'cr4' ORDER BY policy")
    assert [p["policy"] for p in policies] == ["random", "sac"]

    other = "0.4,0.0,0.4,0.0,0.4,0.0,0.4,0.0"  # no specialist distilled for it: collect distils one now
    specialists = [r["model_id"] for r in Store(store).models() if r["kind"] == "specialist"]
    res = run("collect", "--env", "crawler", "--morphology", "cr4", "--design", other, "--episodes", "1",
              "--max-steps", "10", "--policy", "sac", "--from-generalist", "--distill-iters", "7", "--train-iters", "1",
              "--seed", "3", "--store", str(store), "--json")
    st = Store(store)
    new = [r for r in st.models() if r["kind"] == "specialist" and r["model_id"] not in specialists]
    (distilled,) = [r for r in new if r["model_id"] != res["model_id"]]  # and the one collect trained from it
    _, meta4 = load_specialist(model_folder(st, distilled))
    assert meta4["design"] == [0.4, 0.0] * 4 and meta4["config"]["distill"]["iterations"] == 7
    assert res["episodes"] == 1 and meta4["generalist"] == again["model_id"]
    _, saved = load_specialist(model_folder(st, next(r for r in new if r["model_id"] == res["model_id"])))
    assert saved["started_from"] == distilled["model_id"] and saved["trained_by"] == "collect"
    again_res = run("collect", "--env", "crawler", "--morphology", "cr4", "--design", other, "--episodes", "1",
                    "--max-steps", "5", "--policy", "sac", "--from-generalist", "--train-iters", "1", "--seed", "4",
                    "--store", str(store), "--json")
    st = Store(store)
    _, later = load_specialist(model_folder(st, next(r for r in st.models() if r["model_id"] == again_res["model_id"])))
    assert later["started_from"] == distilled["model_id"]  # the distilled one, not the newer one collect trained


def test_resume_keeps_the_generalists_config_and_architecture(store: Path) -> None:
    run("train-generalist", "--env", "crawler", "--iterations", "2", "--store", str(store), "--json", *SMALL,
        "--set", "graph_sac.alpha=0.02")
    (resumed,) = run("train-generalist", "--env", "crawler", "--iterations", "2", "--resume", "--store", str(store),
                     "--json", "--set", "graph_sac.actor_lr=1e-4")
    gen, meta = load_generalist(model_folder(Store(store), {"path": f"checkpoints/{resumed['model_id']}"}))
    recorded = meta["config"]["graph_sac"]
    assert (recorded["hidden_state"], recorded["output_hidden"], recorded["alpha"]) == (8, [16], 0.02)  # the parent's
    assert recorded["actor_lr"] == 1e-4 and gen.optimizer.param_groups[0]["lr"] == 1e-4  # the new setting, in use
    assert resumed["iterations_total"] == 4 and resumed["parent"] is not None

    models = len(Store(store).models())
    result = CliRunner().invoke(app, ["train-generalist", "--env", "crawler", "--iterations", "2", "--resume",
                                      "--store", str(store), "--set", "graph_sac.output_hidden=[32]"])
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert "keeps its architecture: graph_sac.output_hidden is (16,), not (32,)" in result.output
    assert len(Store(store).models()) == models


def test_errors_users_can_cause_are_one_line(tmp_path: Path, store: Path) -> None:
    runner = CliRunner()
    empty = runner.invoke(app, ["train-generalist", "--env", "crawler", "--store", str(tmp_path / "none")])
    assert empty.exit_code == 1 and "collect" in empty.output
    no_gen = runner.invoke(app, ["distill", "--env", "crawler", "--morphology", "cr3", "--design", "random", "--store", str(store)])
    assert no_gen.exit_code == 1 and "train-generalist" in no_gen.output
    bad = runner.invoke(app, ["train-generalist", "--env", "crawler", "--store", str(store), "--set", "graph_sac.nope=1"])
    assert bad.exit_code == 1 and "unknown key" in bad.output


def test_train_generalists_of_every_stored_family_then_resume_each(store: Path, tmp_path: Path) -> None:
    hc2 = get_morphology("halfcheetah", "hc2")
    collect(Store(store), hc2, "random", 1, RandomPolicy(hc2.dof, seed=5), seed=5, max_steps=30)
    st, overrides = Store(store), SMALL[1::2]
    calls: list[tuple[str, int, int]] = []
    first = train_generalists(st, None, None, [*overrides, "graph_sac.alpha=0.02"], 2, seed=0,
                              progress=lambda family, it, total, _: calls.append((family, it, total)))
    assert [r["family"] for r in first] == ["crawler", "halfcheetah"] and all(r["parent"] is None for r in first)
    assert calls == [("crawler", 1, 2), ("crawler", 2, 2), ("halfcheetah", 1, 2), ("halfcheetah", 2, 2)]
    resumed = train_generalists(st, None, None, ["graph_sac.actor_lr=1e-4"], 1, resume=True)
    assert [r["parent"] for r in resumed] == [r["model_id"] for r in first]
    for r in resumed:  # each family continues with its parent's config, the overrides applied on top
        recorded = load_generalist(model_folder(st, {"path": f"checkpoints/{r['model_id']}"}))[1]["config"]["graph_sac"]
        assert (recorded["hidden_state"], recorded["alpha"], recorded["actor_lr"]) == (8, 0.02, 1e-4)
    with pytest.raises(NoDataError, match="holds no episodes"):
        train_generalists(Store(tmp_path / "empty"))

"""`sgmorph verify` at a tiny budget, with real simulation, training and store: proposals and
random controls of the same graph trained from scratch and compared by evaluation return."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from sgmorph.collect import RandomPolicy, collect
from sgmorph.measures import evaluation_return
from sgmorph.store.provenance import EVALUATION, PURPOSE_SQL
from sgmorph.config import SACConfig
from sgmorph.design.controls import uniform_designs
from sgmorph.design.training import Budget, body_hash, job_key, training_digest
from sgmorph.design.checks import VERIFY_DIR
from sgmorph.errors import VerifyError
from sgmorph.morphology import Morphology, load_family
from sgmorph.store import Store
from sgmorph_cli.app import app

TINY = ["--controls", "1", "--controls-from", "uniform", "--seeds", "0", "--episodes", "2", "--updates", "2", "--max-steps", "8",
        "--eval-episodes", "2", "--workers", "1"]


JOBS = Path(VERIFY_DIR) / "jobs" / training_digest(Budget(2, 2, 8, 2), SACConfig())
"""The job folder of TINY's trainings, relative to the store."""


def key(m: Morphology, design: list[float], seed: int = 0) -> str:
    return job_key(m.family, m.id, body_hash(m), design, seed)


def invoke(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def build_proposed(root: Path, episodes: int, search: list[str]) -> list[dict]:
    """Episodes of two designs of hc2 and one of hc3b, a generalist trained on them, and a
    proposal set of both graphs searched with `search`; the proposal rows."""
    store = Store(root)
    fam = load_family("halfcheetah")
    for k, mid in enumerate(("hc2", "hc2", "hc3b")):
        m = fam.morphology(mid)
        collect(store, m, "random", episodes=episodes, policy=RandomPolicy(m.dof, seed=k), seed=10 * k, max_steps=8)
    code, _, err = invoke("train-generalist", "--env", "halfcheetah", "--iterations", "3", "--store", str(root))
    assert code == 0, err
    code, out, err = invoke("propose", "--env", "halfcheetah", "--top", "2", "--json", "--store", str(root), *search)
    assert code == 0, err
    return json.loads(out)


@pytest.fixture(scope="module")
def proposed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    """A store with episodes of hc2 and hc3b, a generalist trained on them, and a proposal set."""
    root = tmp_path_factory.mktemp("verify") / "store"
    return root, build_proposed(root, 2, ["--particles", "4", "--pso-iters", "2", "--start-states", "4"])


def test_verify_trains_proposals_and_controls_and_reports_the_contract(proposed):
    root, rows = proposed
    code, out, err = invoke("verify", "--json", "--store", str(root), *TINY)
    assert code == 0, err
    result = json.loads(out)
    assert {"pairs", "wins", "win_rate", "win_rate_interval", "p_value", "median_difference", "ratio", "arms",
            "rank", "spearman", "spearman_within_graph", "designs"} <= set(result)
    assert result["proposal_set"] == rows[0]["proposal_set"] and result["model_id"] == rows[0]["model"]
    assert list(result["arms"]) == ["uniform"]  # the top-level figures are the first arm's
    assert all(result[k] == v for k, v in result["arms"]["uniform"].items())
    assert result["pairs"] == 2 and 0 <= result["wins"] <= 2 and result["win_rate"] == result["wins"] / 2
    low, high = result["win_rate_interval"]
    assert low is None or 0 <= low <= result["win_rate"] <= high <= 1  # None: no spread between 2 proposals
    assert result["rank"]["weighting"] == "n_g - 1" and result["rank"]["graphs"] == 0  # 2 designs per graph
    assert result["rank"]["graphs_skipped"] == 2 and result["rank"]["kendall_tau_b"] is None
    designs = result["designs"]
    assert sorted(d["arm"] for d in designs) == ["control", "control", "proposed", "proposed"]
    assert all(d["source"] == ("proposal" if d["arm"] == "proposed" else "uniform") for d in designs)
    assert {d["morphology"] for d in designs} == {"hc2", "hc3b"}
    fam = load_family("halfcheetah")
    for d in designs:
        assert {"arm", "source", "morphology", "design", "score", "achieved", "seed"} <= set(d) and d["seed"] == 0
        assert isinstance(d["score"], float)
        m = fam.morphology(d["morphology"])
        m.validate_design(d["design"])
        if d["arm"] == "proposed":
            assert d["design"] == next(r["design"] for r in rows if r["morphology"] == d["morphology"])
        else:  # the control is the recorded seed's random design of the graph
            assert d["design"] == pytest.approx(uniform_designs(m, 1, 0)[0].tolist())
        # the achieved value is the evaluation return of the stored deterministic episodes
        job = Store(root / JOBS / key(m, d["design"]))
        episodes = job.query(f'SELECT "return", num_steps, {PURPOSE_SQL} AS purpose FROM episodes')
        evaluation = [e for e in episodes if e["purpose"] == EVALUATION]
        training = [e for e in episodes if e["purpose"] != EVALUATION]
        assert len(evaluation) == 2 and len(training) == 2
        assert d["achieved"] == pytest.approx(evaluation_return([e["return"] for e in evaluation]))
        assert all(e["num_steps"] <= 8 for e in episodes)
    proposals = [d["achieved"] for d in designs if d["arm"] == "proposed"]
    controls = [d["achieved"] for d in designs if d["arm"] == "control"]
    if np.mean(controls) > 0:
        assert result["ratio"] == pytest.approx(np.mean(proposals) / np.mean(controls))
    saved = json.loads((root / VERIFY_DIR / f"{result['verify_id']}.json").read_text())
    assert saved["wins"] == result["wins"] and saved["designs"] == designs
    with Image.open(result["plot"]) as image:
        assert image.format == "PNG" and image.size[0] > 300


def test_a_rerun_trains_nothing_again_and_propose_shows_the_check(proposed):
    root, _ = proposed
    jobs = root / JOBS
    before = {p: p.stat().st_mtime_ns for p in jobs.glob("*.json")}
    code, out, err = invoke("verify", "--json", "--store", str(root), *TINY)
    assert code == 0, err
    assert {p: p.stat().st_mtime_ns for p in jobs.glob("*.json")} == before  # every training was kept
    code, out, err = invoke("propose", "--env", "halfcheetah", "--top", "1", "--particles", "4", "--pso-iters", "2",
                            "--start-states", "4", "--json", "--store", str(root))
    assert code == 0, err
    verified = json.loads(out)[0]["calibration"]["verify"]
    assert verified is not None and verified["pairs"] == 2


def test_a_killed_training_is_redone(proposed):
    root, rows = proposed
    jobs = root / JOBS
    name = key(load_family("halfcheetah").morphology(rows[0]["morphology"]), rows[0]["design"])
    (jobs / f"{name}.json").unlink()  # as if killed after its episodes, before its result
    code, out, err = invoke("verify", "--json", "--store", str(root), *TINY)
    assert code == 0, err
    assert (jobs / f"{name}.json").exists()
    assert len(Store(jobs / name).query("SELECT * FROM episodes")) == 4  # redone from the start, not appended


@pytest.mark.parametrize(("extra", "message"), [
    (["--proposals", "p-nope"], "no proposal set 'p-nope'"),
    (["--design", "0.3,0.3"], "--design needs --env and --morphology"),
    (["--env", "halfcheetah", "--morphology", "hc2", "--design", "0.3,0.9"], "outside"),
])
def test_verify_errors_are_one_line(proposed, extra, message):
    root, _ = proposed
    code, _, err = invoke("verify", "--store", str(root), *TINY, *extra)
    assert code == 1 and message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_budget_refuses_nothing_to_train():
    with pytest.raises(VerifyError, match="--episodes must be at least 1"):
        Budget(episodes=0)

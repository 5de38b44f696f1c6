"""Pictures that answer questions: films of stored episodes, maps with readable axes, and
propose's warning when a ranking is within the twin gap."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image
from typer.testing import CliRunner

from sgmorph.collect import RandomPolicy, run_episode
from sgmorph.design.records import Candidate, twin_gap_ties
from sgmorph.design.objective import Objective
from sgmorph.morphology import get_morphology, load_family
from sgmorph.report.landscape import design_landscape
from sgmorph.sim import MorphEnv
from sgmorph.sim.bullet import pybullet as p
from sgmorph.sim.render import ffmpeg_executable, stored_episode
from sgmorph.store import Store
from sgmorph_cli.app import app
from tests.test_design_support import KnownQ, start_states
from tests.test_propose import TINY, stores  # noqa: F401  (module fixture: a store with a generalist)

HC3 = get_morphology("halfcheetah", "hc3b")
DESIGN = [0.45, 0.3, 0.5]


def links(env: MorphEnv) -> np.ndarray:
    """World positions (1 + N, 3) of the torso and each limb's joint, by forward kinematics of the
    current joint states (getLinkState's cached positions lag a physics substep behind)."""
    return np.array([p.getLinkState(env._robot, j, computeForwardKinematics=True, physicsClientId=env._client)[4]
                     for j in range(2, 3 + env.num_nodes)])


class RecordingPolicy(RandomPolicy):
    """Random actions; records where the simulator put the robot's links before each action."""

    def __init__(self, env: MorphEnv, seed: int) -> None:
        super().__init__(env.num_nodes, seed)
        self.env, self.positions = env, []

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        self.positions.append(links(self.env))
        return super().act(obs)


@pytest.fixture(scope="module")
def filmed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, np.ndarray]:
    """A store with one simulated episode of hc3b (60 steps), its id and the simulated link
    positions [T + 1, 1 + N, 3] at every step."""
    root = tmp_path_factory.mktemp("pictures") / "store"
    env = MorphEnv(HC3, DESIGN, max_steps=60)
    policy = RecordingPolicy(env, seed=3)
    episode = run_episode(env, policy, seed=4)
    positions = np.array(policy.positions + [links(env)])
    env.close()
    (episode_id,) = Store(root).write_episodes(HC3, DESIGN, [episode])
    return root, episode_id, positions


def invoke(*args: str):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(app, list(args))


def test_a_film_replays_the_stored_states(filmed) -> None:
    root, episode_id, simulated = filmed
    morphology, row, obs, x = stored_episode(Store(root), episode_id)
    assert morphology.id == "hc3b" and row["design"] == DESIGN and len(obs) == len(simulated) == 61
    env = MorphEnv(morphology, DESIGN, render_mode="rgb_array")
    placed = []
    for t in range(len(obs)):
        env.place(obs[t], x[t] + simulated[0, 0, 0])
        placed.append(links(env))
    env.close()
    placed = np.array(placed)
    assert np.ptp(simulated[:, 0, 0]) > 0.02  # the robot moved along x
    # heights and the limbs' joints where the simulator had them; x integrated from the velocity
    np.testing.assert_allclose(placed[..., 2], simulated[..., 2], atol=1e-5)
    np.testing.assert_allclose(placed[..., 0], simulated[..., 0], atol=5e-3)


def gif_frames(path: Path) -> list[np.ndarray]:
    with Image.open(path) as image:
        frames = []
        for k in range(image.n_frames):
            image.seek(k)
            frames.append(np.asarray(image.convert("RGB")))
    return frames


def robot_pixels(frame: np.ndarray) -> np.ndarray:
    """Where the frame shows the robot's limbs (saturated reds, blues, greens; not the grey-blue ground)."""
    f = frame.astype(int)
    return (f.max(axis=-1) - f.min(axis=-1) > 90) & (f.min(axis=-1) < 120)


def test_render_episode_writes_a_real_time_gif_of_the_robot(filmed, tmp_path: Path) -> None:
    root, episode_id, _ = filmed
    out = tmp_path / "run.gif"
    result = invoke("render", "--episode", episode_id, "-o", str(out), "--store", str(root), "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout) == {"path": str(out), "episode": episode_id}
    frames = gif_frames(out)
    assert len(frames) == 21  # every third of 61 states, the last included
    with Image.open(out) as image:
        assert image.info["duration"] == 50  # 3 steps of 16.5 ms: real time
    for frame in frames:
        assert robot_pixels(frame).sum() > 500  # the robot is in every frame
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 1.0  # and it moves


def test_render_episode_writes_an_mp4(filmed, tmp_path: Path) -> None:
    if ffmpeg_executable() is None:
        pytest.skip("no ffmpeg: pip install 'sgmorph[video]'")
    root, episode_id, _ = filmed
    out = tmp_path / "run.mp4"
    result = invoke("render", "--episode", episode_id, "-o", str(out), "--store", str(root))
    assert result.exit_code == 0, result.output
    png = tmp_path / "frame.png"
    subprocess.run([ffmpeg_executable(), "-loglevel", "error", "-i", str(out), "-frames:v", "1", str(png)], check=True)
    frame = np.asarray(Image.open(png).convert("RGB"))
    assert frame.shape == (400, 640, 3) and robot_pixels(frame).sum() > 1000
    probe = subprocess.run([ffmpeg_executable(), "-i", str(out), "-f", "null", "-"], capture_output=True, text=True)
    assert re.findall(r"frame=\s*(\d+)", probe.stderr)[-1] == "31"  # every second of 61 states, the last included


def test_collect_video_films_the_last_episode(tmp_path: Path) -> None:
    out = tmp_path / "last.gif"
    result = invoke("collect", "--env", "halfcheetah", "--morphology", "hc2", "--design", "0.4,0.4", "--episodes", "2",
                    "--max-steps", "9", "--seed", "1", "--video", str(out), "--store", str(tmp_path / "s"), "--json")
    assert result.exit_code == 0, result.output
    shown = json.loads(result.stdout)
    assert shown["video"] == str(out) and len(gif_frames(out)) == 4  # states 0, 3, 6, 9 of the last episode
    assert "hc2" in result.stdout


def test_film_errors_are_one_line_and_write_nothing(filmed, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root, episode_id, _ = filmed
    base = ["render", "--store", str(root)]

    def line(result, code: int = 1) -> str:  # type: ignore[no-untyped-def]
        lines = [x for x in result.output.splitlines() if x.strip()]
        assert result.exit_code == code and len(lines) == 1, result.output
        return lines[0]

    assert "must end in .gif or .mp4" in line(invoke(*base, "--episode", episode_id, "-o", str(tmp_path / "a.avi")))
    assert "no episode 'nope'" in line(invoke(*base, "--episode", "nope", "-o", str(tmp_path / "a.gif")))
    assert "leave out --env" in line(invoke(*base, "--episode", episode_id, "--env", "crawler"), 2)
    assert "--env and --morphology" in line(invoke(*base), 2)
    video = ["collect", "--env", "crawler", "--morphology", "cr3", "--video", str(tmp_path / "v.webm"),
             "--store", str(tmp_path / "s")]
    assert "must end in .gif or .mp4" in line(invoke(*video))
    monkeypatch.setattr("shutil.which", lambda name: None)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # no ffmpeg anywhere
    assert "needs ffmpeg" in line(invoke(*base, "--episode", episode_id, "-o", str(tmp_path / "a.mp4")))
    assert not list(tmp_path.iterdir())


def test_a_two_parameter_map_has_the_parameters_as_axes() -> None:
    m = load_family("halfcheetah").morphology("hc2")
    opt = np.array([0.5, -0.5])
    objective = Objective(KnownQ(opt), m, *start_states(m, 4))
    land = design_landscape(objective, m.design_space, {"stored designs": m.design_space.sample(3, seed=0)},
                            m.design_space.denormalise(opt), "hc2", resolution=21)
    assert land.labels == ("bthigh.length", "fthigh.length") and land.axes is None
    np.testing.assert_allclose([land.grid_x[0], land.grid_x[-1], land.grid_y[0], land.grid_y[-1]], [0.2, 0.6, 0.2, 0.6])
    j, i = np.unravel_index(np.argmax(land.values), land.values.shape)
    # the best grid point is the known optimum, in the parameters' own units (0.5, 0.3)
    assert (land.grid_x[i], land.grid_y[j]) == pytest.approx((0.5, 0.3), abs=0.02)
    np.testing.assert_allclose(land.markers["stored designs"], m.design_space.sample(3, seed=0))
    assert land.axes_json()[0] == {"label": "bthigh.length", "parameter": "bthigh.length", "loadings": {"bthigh.length": 1.0}}


def test_a_pca_map_labels_its_loadings() -> None:
    m = load_family("halfcheetah").morphology("hc3b")
    objective = Objective(KnownQ(np.zeros(3)), m, *start_states(m, 4))
    rng = np.random.default_rng(0)
    # designs spread along bshin.length mostly, then bthigh.length
    unit = np.column_stack([rng.normal(0, 0.3, 40), rng.normal(0, 0.8, 40), rng.normal(0, 0.02, 40)])
    designs = m.design_space.denormalise(np.clip(unit, -1, 1))
    land = design_landscape(objective, m.design_space, {"PSO particles": designs}, designs[0], "hc3b", resolution=8)
    x_label, y_label = land.labels
    assert x_label.startswith("PC 1 (") and "bshin.length" in x_label.split(":")[1].split()[1]
    assert "bthigh.length" in y_label.split(":")[1].split()[1]
    pc1, pc2 = land.axes_json()
    assert abs(pc1["loadings"]["bshin.length"]) > 0.9 and abs(pc2["loadings"]["bthigh.length"]) > 0.9
    assert sum(v * v for v in pc1["loadings"].values()) == pytest.approx(1.0)  # unit axes
    assert pc1["explained"] > pc2["explained"] > 0


def candidates(scores: list[float], gaps: list[float]) -> list[Candidate]:
    return [Candidate(HC3, np.zeros(3), s, g, {}, None) for s, g in zip(scores, gaps)]  # type: ignore[arg-type]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(0, 2)), min_size=1, max_size=8))
def test_twin_gap_ties_compare_each_margin_with_both_gaps(pairs) -> None:
    pairs = sorted(pairs, key=lambda p: -p[0])
    scores, gaps = [p[0] for p in pairs], [p[1] for p in pairs]
    margins, ties = twin_gap_ties(candidates(scores, gaps))
    assert margins[-1] is None and ties[-1] is False
    for k in range(len(pairs) - 1):
        assert margins[k] == pytest.approx(scores[k] - scores[k + 1])
        assert ties[k] == (scores[k] - scores[k + 1] < max(gaps[k], gaps[k + 1]))


def test_propose_marks_ties_and_says_when_fewer_graphs_have_data(stores) -> None:  # noqa: F811
    args = ["propose", "--env", "halfcheetah", "--top", "5", "--store", str(stores["full"]), *TINY]
    result = invoke(*args, "--json")
    assert result.exit_code == 0, result.output
    rows = json.loads(result.stdout)
    assert len(rows) == 2  # two graphs have episodes
    first, second = rows
    assert first["margin_to_next"] == pytest.approx(first["score"] - second["score"])
    assert first["within_twin_gap"] == (first["margin_to_next"] < max(first["uncertainty"], second["uncertainty"]))
    assert second["margin_to_next"] is None and second["within_twin_gap"] is False
    assert "2 candidates, not --top 5: one per graph, and only 2 graphs of halfcheetah have stored episodes" in result.stderr
    table = invoke(*args)
    assert table.exit_code == 0 and "not --top 5" in table.stdout
    assert ("1*≈" in table.stdout) == first["within_twin_gap"]
    assert ("within the twin gap" in table.stdout) == first["within_twin_gap"]
    assert "not --top" not in invoke(*args[:4], "2", *args[5:]).output  # --top 2: both shown, nothing to say

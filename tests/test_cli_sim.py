"""`sgmorph envs` and `sgmorph render`, through the real CLI."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
from typer.testing import CliRunner

from sgmorph_cli.app import app


def test_envs_json_shape(runner: CliRunner) -> None:
    result = runner.invoke(app, ["envs", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    names = [f["name"] for f in data]
    assert names[:4] == ["halfcheetah", "crawler", "multiped", "multiped-stairs"]
    hc6 = next(m for m in data[0]["morphologies"] if m["id"] == "hc6")
    assert hc6["dof"] == 6 and len(hc6["parents"]) == 6
    assert hc6["params"][0] == {"name": "bthigh.length", "low": 0.2, "high": 0.6}


def test_envs_table_lists_graphs(runner: CliRunner) -> None:
    result = runner.invoke(app, ["envs", "--env", "crawler"])
    assert result.exit_code == 0
    assert "cr6b" in result.stdout and "orientation [-1, 1]" in result.stdout


def image(path: Path) -> np.ndarray:
    return mpimg.imread(path)[..., :3]


def test_render_shows_the_robot_and_designs_differ(runner: CliRunner, tmp_path: Path) -> None:
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for path, design in ((a, "0.6,0.6,0.6,0.6,0.6,0.6"), (b, "0.2,0.2,0.2,0.2,0.2,0.2")):
        result = runner.invoke(app, ["render", "--env", "halfcheetah", "--morphology", "hc6", "--design", design, "-o", str(path)])
        assert result.exit_code == 0, result.output
    img_a, img_b = image(a), image(b)
    assert img_a.std() > 0.05  # not a blank image
    # The robot's dark torso is drawn; the two designs give different pictures.
    assert (img_a.max(axis=-1) < 0.3).sum() > 200
    assert np.abs(img_a - img_b).mean() > 0.01


def test_render_random_design_is_seeded(runner: CliRunner, tmp_path: Path) -> None:
    paths = [tmp_path / f"{k}.png" for k in range(3)]
    designs = []
    for path, seed in zip(paths, (1, 1, 2)):
        result = runner.invoke(app, ["render", "--env", "crawler", "--morphology", "cr3", "--seed", str(seed), "-o", str(path), "--json"])
        assert result.exit_code == 0, result.output
        shown = json.loads(result.stdout)
        assert (shown["path"], shown["family"], shown["morphology"]) == (str(path), "crawler", "cr3")
        designs.append(shown["design"])
    assert designs[0] == designs[1] != designs[2]
    assert np.array_equal(image(paths[0]), image(paths[1]))
    assert not np.array_equal(image(paths[0]), image(paths[2]))


def one_line_error(result, status: int = 1) -> str:  # type: ignore[no-untyped-def]
    """The one line of a failed command (status 1: an error; 2: a usage error)."""
    assert result.exit_code == status, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1, result.output
    assert "Traceback" not in result.output
    return lines[0]


def test_bad_input_gives_one_line_and_exit_1(runner: CliRunner, tmp_path: Path) -> None:
    out = tmp_path / "x.png"
    base = ["render", "-o", str(out)]
    assert "no morphology 'hc9'" in one_line_error(runner.invoke(app, base + ["--env", "halfcheetah", "--morphology", "hc9"]))
    assert "unknown family" in one_line_error(runner.invoke(app, base + ["--env", "walker", "--morphology", "w1"]))
    assert "outside [0.2, 0.6]" in one_line_error(runner.invoke(app, base + ["--env", "halfcheetah", "--morphology", "hc2", "--design", "0.3,0.9"]))
    assert "needs 2" in one_line_error(runner.invoke(app, base + ["--env", "halfcheetah", "--morphology", "hc2", "--design", "0.3"]))
    not_numbers = runner.invoke(app, base + ["--env", "halfcheetah", "--morphology", "hc2", "--design", "a,b"])
    assert "comma-separated numbers" in one_line_error(not_numbers, status=2)  # a usage error
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": "1.0", "name": "bad", "torso": {}}')
    line = one_line_error(runner.invoke(app, ["envs", "--env", str(bad)]))
    assert str(bad) in line and "torso" in line
    assert not out.exists()


def test_user_family_works_like_a_builtin(runner: CliRunner, tmp_path: Path) -> None:
    from tests.test_morphology import USER_FAMILY, write_family

    path = write_family(tmp_path, USER_FAMILY)
    result = runner.invoke(app, ["render", "--env", str(path), "--morphology", "dog4", "-o", str(tmp_path / "dog.png")])
    assert result.exit_code == 0, result.output
    assert image(tmp_path / "dog.png").std() > 0.05


def test_failing_command_leaves_no_progress_bar(runner: CliRunner, tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()  # a store without episodes: the error comes once training has started
    result = runner.invoke(app, ["train-generalist", "--env", "halfcheetah", "--store", str(tmp_path / "empty")])
    assert "holds no transitions" in one_line_error(result)

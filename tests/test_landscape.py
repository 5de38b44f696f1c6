"""The design-space map: PCA plane, objective over a grid, and a PNG that is not blank."""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib import image as mpimg
from typer.testing import CliRunner

from sgmorph.design.objective import Objective
from sgmorph.errors import AdvisorError
from sgmorph.morphology import load_family
from sgmorph.report.landscape import design_landscape, pca_plane, plot_landscape
from sgmorph_cli.app import app
from tests.test_design_support import KnownQ, start_states
from tests.test_propose import stores  # noqa: F401  (module fixture: a store with a generalist)

OPT = np.array([0.3, -0.5, 0.7])


def test_pca_plane_finds_the_spread_directions():
    rng = np.random.default_rng(0)
    t = rng.normal(size=(200, 2)) * [1.0, 0.3]
    directions = np.array([[1, 1, 0, 0], [0, 0, 1, -1]]) / np.sqrt(2)
    mean, axes, explained = pca_plane(t @ directions + 0.2)
    np.testing.assert_allclose(np.abs(axes @ directions.T), np.eye(2), atol=0.05)
    np.testing.assert_allclose(mean, 0.2, atol=0.1)
    assert explained[0] > explained[1] > 0 and explained.sum() == pytest.approx(1.0)


def test_landscape_values_are_the_objective_on_the_plane(tmp_path):
    m = load_family("halfcheetah").morphology("hc3b")
    objective = Objective(KnownQ(OPT), m, *start_states(m, 4))
    designs = m.design_space.sample(50, seed=0)
    best = m.design_space.denormalise(OPT)
    land = design_landscape(objective, m.design_space, {"PSO particles": designs}, best, "hc3b", resolution=20)
    assert land.values.shape == (20, 20) and np.all(np.isfinite(land.values))
    j, i = 7, 11
    point = land.mean + land.grid_x[i] * land.axes[0] + land.grid_y[j] * land.axes[1]
    expected = objective(m.design_space.denormalise(np.clip(point, -1, 1))[None])[0]
    assert land.values[j, i] == pytest.approx(expected, abs=1e-6)
    assert land.values.max() - land.values.min() > 0.05
    path = plot_landscape(land, tmp_path / "maps" / "hc3b.png")
    assert path.is_file() and not list(path.parent.glob(".*"))  # no temporary file left


def test_landscape_of_one_design_is_an_error():
    m = load_family("halfcheetah").morphology("hc3b")
    objective = Objective(KnownQ(OPT), m, *start_states(m, 4))
    one = m.design_space.sample(1, seed=0)
    with pytest.raises(AdvisorError, match="less than two dimensions"):
        design_landscape(objective, m.design_space, {"stored designs": np.repeat(one, 3, axis=0)}, one[0], "x")


def test_landscape_command_writes_a_map(stores, tmp_path):  # noqa: F811
    out = tmp_path / "map.png"
    result = CliRunner().invoke(app, ["landscape", "--env", "halfcheetah", "--morphology", "hc2", "-o", str(out),
                                      "--particles", "12", "--pso-iters", "3", "--resolution", "30",
                                      "--start-states", "8", "--store", str(stores["full"]), "--json"])
    assert result.exit_code == 0, result.stderr
    shown = json.loads(result.stdout)
    assert {k: shown[k] for k in ("path", "family", "morphology")} == {"path": str(out), "family": "halfcheetah", "morphology": "hc2"}
    pixels = mpimg.imread(out)[..., :3]
    assert pixels.shape[0] > 400 and pixels.shape[1] > 500
    colours = np.unique((pixels * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 200  # a colour map, not a blank or flat image
    assert pixels.std() > 0.1


def test_landscape_for_a_graph_without_data_is_an_error(stores, tmp_path):  # noqa: F811
    result = CliRunner().invoke(app, ["landscape", "--env", "halfcheetah", "--morphology", "hc6", "-o",
                                      str(tmp_path / "x.png"), "--store", str(stores["full"])])
    assert result.exit_code == 1 and "no start states" in result.stderr
    assert not (tmp_path / "x.png").exists()

"""Bad input on the command line: one line on stderr, nothing written; exit 2 for a usage
error (a bad option or argument), 1 for other errors (docs/cli.md, "Exit statuses")."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sgmorph.config import ConfigError, load_config
from sgmorph.errors import UnknownMorphologyError
from sgmorph.outputs import OutputError, write_atomic
from sgmorph_cli.app import app
from tests.cli_params import float_options
from tests.test_cli_sim import one_line_error

RENDER = ["render", "--env", "halfcheetah", "--morphology", "hc2"]


@pytest.mark.parametrize("args, expected", [
    (["collect", "--env", "halfcheetah", "--morphology", "hc2", "--episodes", "0"], "'--episodes'"),
    (["propose", "--env", "halfcheetah", "--select", "best"], "--select: must be one of greedy, rank, not 'best'"),
    (["propose", "--env", "halfcheetah", "--precision", "half"], "--precision: must be one of auto, float32, bfloat16"),
    (["landscape", "--env", "halfcheetah", "--morphology", "hc2", "--precision", "half"], "--precision: must be one of"),
    (["coadapt", "--env", "halfcheetah", "--method", "best"], "--method: must be one of sgmorph, random, predictor"),
    (["coadapt", "--env", "halfcheetah", "--scale", "huge"], "--scale: must be one of paper, small, tiny, not 'huge'"),
    (["coadapt", "--env", "halfcheetah", "--precision", "half"], "--precision: must be one of"),
    (["import", "x.csv", "--mapping", "m.yaml", "--format", "xls"], "--format: must be one of auto, rosbag2, mcap"),
    (["landscape", "--env", "halfcheetah", "--morphology", "hc2", "--bogus"], "No such option: --bogus"),
    (["import", "x.csv"], "Missing option '--mapping'"),
    (["landscape", "--env", "halfcheetah", "--morphology", "hc2", "--resolution", "1"], "'--resolution'"),
    (["propose", "--env", "halfcheetah", "--particles", "0"], "'--particles'"),
    (["nosuchcommand"], "No such command"),
])
def test_usage_errors_are_one_line_and_exit_2(runner: CliRunner, args: list[str], expected: str) -> None:
    line = one_line_error(runner.invoke(app, args), status=2)
    assert line.startswith("error: sgmorph") and expected in line


def test_the_float_options_are_found() -> None:
    assert {("coadapt", "--gnn-prior"), ("coadapt", "--gnn-start-fraction"), ("sweep", "--num-cpus"),
            ("store", "query", "--timeout")} <= set(float_options())


@pytest.mark.parametrize("option", float_options(), ids=" ".join)
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_every_float_option_refuses_nan_and_inf(runner: CliRunner, tmp_path: Path, option: tuple[str, ...],
                                                value: str) -> None:
    line = one_line_error(runner.invoke(app, [*option, value], env={"SGMORPH_STORE": str(tmp_path / "s")}), status=2)
    assert f"'{option[-1]}'" in line and "must be a finite number" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [
    RENDER + ["--design", "random"],
    ["collect", "--env", "halfcheetah", "--morphology", "hc2", "--episodes", "1"],
    ["propose", "--env", "halfcheetah"],
    ["distill", "--env", "halfcheetah", "--morphology", "hc2"],
    ["quickstart"],
])
def test_a_negative_seed_is_refused(runner: CliRunner, tmp_path: Path, command: list[str]) -> None:
    line = one_line_error(runner.invoke(app, command + ["--seed", "-1"], env={"SGMORPH_STORE": str(tmp_path / "s")}), status=2)
    # the range check's wording is typer's: "not in the range x>=0" (0.28), "greater than or equal to 0" (0.29)
    assert "'--seed'" in line and re.search(r"(>=|greater than or equal to )0\b", line)
    assert list(tmp_path.iterdir()) == []  # no store was started


@pytest.mark.parametrize("args", [
    ["--debug", "render", "--env", "halfcheetah", "--morphology", "hc9"],
    ["render", "--env", "halfcheetah", "--morphology", "hc9", "--debug"],  # where users add it to a failed command
])
def test_debug_shows_the_error_with_its_traceback(runner: CliRunner, args: list[str]) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 1 and isinstance(result.exception, UnknownMorphologyError)
    plain = runner.invoke(app, [a for a in args if a != "--debug"])
    assert isinstance(plain.exception, SystemExit) and "no morphology 'hc9'" in one_line_error(plain)


def test_debug_after_a_double_dash_is_an_argument(runner: CliRunner) -> None:
    line = one_line_error(runner.invoke(app, RENDER + ["--", "--debug"]), status=2)
    assert "unexpected extra argument(s) (--debug)" in line


def test_help_is_not_an_error(runner: CliRunner) -> None:
    result = runner.invoke(app, ["render", "--help"])
    assert result.exit_code == 0 and "Usage" in result.output


def test_malformed_lists_are_usage_errors(runner: CliRunner, tmp_path: Path) -> None:
    out = tmp_path / "x.png"
    line = one_line_error(runner.invoke(app, RENDER + ["--design", "0.3,,0.4", "-o", str(out)]), status=2)
    assert "comma-separated numbers" in line and "'0.3,,0.4'" in line
    line = one_line_error(runner.invoke(app, ["distill", "--env", "halfcheetah", "--morphology", "hc2",
                                              "--design", "0.3,abc", "--store", str(tmp_path / "s")]), status=2)
    assert line.startswith("error: sgmorph distill: --design must be") and "'0.3,abc'" in line
    line = one_line_error(runner.invoke(app, ["propose", "--env", "halfcheetah", "--graphs", "hc4,,hc2",
                                              "--store", str(tmp_path / "s")]), status=2)
    assert "--graphs" in line and "empty" in line
    for pin in ("bthigh.length", "bthigh.length=nan"):
        line = one_line_error(runner.invoke(app, ["propose", "--env", "halfcheetah", "--fix", pin,
                                                  "--store", str(tmp_path / "s")]), status=2)
        assert "--fix wants NAME=VALUE" in line
    assert not out.exists() and not (tmp_path / "s").exists()


def test_collect_names_its_policies(runner: CliRunner, tmp_path: Path) -> None:
    base = ["collect", "--env", "halfcheetah", "--morphology", "hc2", "--store", str(tmp_path / "s")]
    line = one_line_error(runner.invoke(app, base + ["--policy", "nosuch"]), status=2)
    assert "--policy: must be one of random, sac, specialist, not 'nosuch'" in line
    assert "need --policy sac" in one_line_error(runner.invoke(app, base + ["--from-generalist"]), status=2)
    line = one_line_error(runner.invoke(app, base + ["--policy", "sac", "--distill-iters", "5"]), status=2)
    assert "--distill-iters needs --from-generalist" in line
    assert not (tmp_path / "s").exists()


def test_unwritable_outputs_are_one_line(runner: CliRunner, tmp_path: Path) -> None:
    folder = tmp_path / "pics"
    folder.mkdir()
    assert "is a folder" in one_line_error(runner.invoke(app, RENDER + ["-o", str(folder)]))
    assert "cannot write" in one_line_error(runner.invoke(app, RENDER + ["-o", "/proc/sgmorph-test/x.png"]))
    assert "must end in .png" in one_line_error(runner.invoke(app, RENDER + ["-o", str(folder / "x.txt")]))
    assert [p.name for p in tmp_path.iterdir()] == ["pics"] and list(folder.iterdir()) == []
    afile = tmp_path / "afile"
    afile.write_text("keep")
    runs = tmp_path / "runs"
    assert "no co-adaptation runs" in one_line_error(runner.invoke(app, ["report", "--runs", str(runs), "--out", str(tmp_path / "rep")]))
    assert not (tmp_path / "rep").exists()  # nothing is made before the runs are found


def test_write_atomic_leaves_nothing_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "out.png"
    target.write_bytes(b"old")

    def half_then_fail(tmp: Path) -> None:
        tmp.write_bytes(b"half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OutputError, match="out.png: cannot write \\(No space left on device\\)"):
        write_atomic(target, half_then_fail)
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["out.png"]
    write_atomic(target, lambda tmp: tmp.write_bytes(b"new"))
    assert target.read_bytes() == b"new" and [p.name for p in tmp_path.iterdir()] == ["out.png"]


@pytest.mark.parametrize("override, message", [
    ("graph_sac.rounds=-2", "graph_sac.rounds: must be 1 or more, got -2"),
    ("graph_sac.batch_per_graph=0", "graph_sac.batch_per_graph: must be 1 or more"),
    ("distill.batch_size=0", "distill.batch_size: must be 1 or more"),
    ("distill.iterations=-1", "distill.iterations: must be 1 or more"),
    ("graph_sac.gamma=1.5", "graph_sac.gamma: must be in [0, 1]"),
    ("distill.stored_action_fraction=2", "must be in [0, 1]"),
    ("sac.actor_lr=0", "sac.actor_lr: must be above 0"),
    ("sac.log_std_min=5", "sac.log_std_min must be below sac.log_std_max"),
])
def test_config_values_out_of_range_are_refused(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("[", "\\[").replace("]", "\\]")):
        load_config(None, [override])


def test_train_generalist_refuses_a_bad_setting_before_touching_the_store(runner: CliRunner, tmp_path: Path) -> None:
    line = one_line_error(runner.invoke(app, ["train-generalist", "--env", "halfcheetah", "--store", str(tmp_path / "s"),
                                              "--set", "graph_sac.iterations=0"]))
    assert "graph_sac.iterations: must be 1 or more" in line
    assert not (tmp_path / "s").exists()


def test_train_generalist_names_an_unknown_family(runner: CliRunner, tmp_path: Path) -> None:
    line = one_line_error(runner.invoke(app, ["train-generalist", "--env", "nosuch", "--store", str(tmp_path)]))
    assert "unknown family 'nosuch'" in line


@pytest.mark.parametrize("command", [
    ["train-generalist", "--env", "halfcheetah"],
    ["distill", "--env", "halfcheetah", "--morphology", "hc2", "--design", "random"],
    ["propose", "--env", "halfcheetah"],
    ["landscape", "--env", "halfcheetah", "--morphology", "hc2"],
])
def test_reading_commands_name_a_missing_store_and_create_nothing(runner: CliRunner, tmp_path: Path,
                                                                   command: list[str]) -> None:
    missing = tmp_path / "typo"
    line = one_line_error(runner.invoke(app, [*command, "--store", str(missing)]))
    assert f"no store at {missing}" in line
    assert not missing.exists()

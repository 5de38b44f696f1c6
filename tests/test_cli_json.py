"""The CLI's contract (docs/cli.md): every command's --json output has the shape of its JSON
schema in schemas/cli/, and docs/cli.md names every command and every flag."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import typer
from typer.testing import CliRunner

from sgmorph_cli.app import app

ROOT = Path(__file__).resolve().parents[1]
SCHEMAS = ROOT / "schemas" / "cli"
DATASETS = ROOT / "datasets"


def commands(group: Any = None, path: tuple[str, ...] = ()) -> dict[str, Any]:
    """Every command of the CLI by its name ('store info'), groups left out."""
    found: dict[str, Any] = {}
    for name, command in (group or typer.main.get_command(app)).commands.items():
        if hasattr(command, "commands"):
            found.update(commands(command, (*path, name)))
        else:
            found[" ".join((*path, name))] = command
    return found


def run_json(runner: CliRunner, *args: str) -> Any:
    result = runner.invoke(app, [*args, "--json"])
    assert result.exit_code == 0, (args, result.output)
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def outputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return session(tmp_path_factory.mktemp("contract"))


def session(tmp: Path) -> dict[str, Any]:
    """The --json output of every command, from one small real session: a store collected,
    a generalist and a specialist trained, designs proposed and verified, the store merged into
    a second one and an episode deleted there, a co-adaptation run and sweep."""
    runner = CliRunner()
    st = ["--store", str(tmp / "store")]
    hc2 = ["--env", "halfcheetah", "--morphology", "hc2"]
    learn = ["--set", "graph_sac.hidden_state=8", "--set", "graph_sac.message_size=8",
             "--set", "graph_sac.output_hidden=[16]", "--set", "graph_sac.batch_per_graph=8"]
    micro = ["--env", "halfcheetah", "--scale", "tiny", "--graphs", "2", "--initial-episodes", "1",
             "--episodes-per-design", "1", "--cycles", "1", "--max-steps", "8", "--set", "sac.train_iters=1",
             "--set", "graph_sac.iters_per_episode=1", "--set", "distill.iterations=2",
             "--set", "distill.dataset_size=16", "--particles", "2", "--pso-iters", "1", "--start-states", "2",
             "--runs", str(tmp / "runs")]
    out: dict[str, Any] = {}
    out["envs"] = run_json(runner, "envs", "--env", "halfcheetah", *st)
    out["collect"] = run_json(runner, "collect", *hc2, "--design", "0.4,0.4", "--episodes", "2", "--max-steps", "20",
                              "--seed", "0", *st)
    out["import"] = run_json(runner, "import", str(DATASETS / "hc3b-run.csv"), "--mapping",
                             str(DATASETS / "csv.mapping.yaml"), *st)
    out["export-episodes"] = run_json(runner, "export-episodes", "--format", "lerobot", "--where", "morphology = 'hc2'",
                                      "-o", str(tmp / "hc2-lerobot"), *st)
    out["render"] = run_json(runner, "render", *hc2, "--design", "0.4,0.4", "--out", str(tmp / "robot.png"))
    out["store info"] = run_json(runner, "store", "info", *st)
    out["store info --by policy"] = run_json(runner, "store", "info", "--by", "policy", *st)
    out["store query"] = run_json(runner, "store", "query", "SELECT family, morphology, count(*) AS n FROM episodes "
                                  "GROUP BY ALL ORDER BY ALL", *st)
    out["train-generalist"] = run_json(runner, "train-generalist", "--env", "halfcheetah", "--iterations", "2",
                                       "--seed", "0", *learn, *st)
    out["distill"] = run_json(runner, "distill", *hc2, "--design", "0.5,0.5", "--iterations", "2", "--dataset-size",
                              "16", "--seed", "0", "--set", "sac.hidden=[16]", *st)
    out["export"] = run_json(runner, "export", "--model", out["distill"]["model_id"], "--out",
                             str(tmp / "policy.onnx"), *st)
    search = ["--particles", "2", "--pso-iters", "1", "--start-states", "2"]
    out["propose"] = run_json(runner, "propose", "--env", "halfcheetah", "--top", "2", *search, *st)
    out["export robot"] = run_json(runner, "export", "--proposal", out["propose"][0]["proposal_set"], "--format", "urdf",
                                   "--out", str(tmp / "robot.urdf"), *st)
    out["score"] = run_json(runner, "score", *hc2, "--design", "0.4,0.4", "--start-states", "2", *st)
    out["landscape"] = run_json(runner, "landscape", *hc2, "--out", str(tmp / "map.png"), "--resolution", "2",
                                *search, *st)
    out["verify"] = run_json(runner, "verify", "--controls", "1", "--controls-from", "best-stored", "--seeds", "0", "--episodes", "1", "--updates",
                             "1", "--max-steps", "8", "--eval-episodes", "1", "--workers", "1", *st)
    out["store validate"] = run_json(runner, "store", "validate", *st)
    out["store compact"] = run_json(runner, "store", "compact", *st)
    out["store models"] = run_json(runner, "store", "models", *st)
    out["store proposals"] = run_json(runner, "store", "proposals", *st)
    out["store settings"] = run_json(runner, "store", "settings", *st)
    merged = ["--store", str(tmp / "merged")]
    out["store merge"] = run_json(runner, "store", "merge", str(tmp / "store"), *merged)
    one = f"episode_id = '{out['import']['episode_ids'][0]}'"
    out["store delete --dry-run"] = run_json(runner, "store", "delete", "--where", one, "--dry-run", *merged)
    out["store delete"] = run_json(runner, "store", "delete", "--where", one, *merged)
    out["store empty-trash"] = run_json(runner, "store", "empty-trash", *merged)
    out["coadapt"] = run_json(runner, "coadapt", "--method", "random", *micro)
    out["sweep"] = run_json(runner, "sweep", "--methods", "random", "--workers", "1", *micro)
    out["report"] = run_json(runner, "report", "--runs", str(tmp / "runs"), "--out", str(tmp / "report"))
    out["quickstart"] = run_json(runner, "quickstart", "--designs-per-graph", "1", "--episodes", "1", "--iterations",
                                 "1", "--top", "1", "--particles", "2", "--pso-iters", "1",
                                 "--store", str(tmp / "quick"))
    return out


JSON_COMMANDS = sorted(name for name, command in commands().items() if any(p.name == "json_out" for p in command.params))


def test_every_command_with_json_is_run_here() -> None:
    assert set(JSON_COMMANDS) == {p.name.removesuffix(".schema.json").replace("_", " ") for p in SCHEMAS.glob("*.json")}


@pytest.mark.parametrize("name", JSON_COMMANDS)
def test_json_output_has_the_shape_of_its_schema(outputs: dict[str, Any], name: str) -> None:
    schema = json.loads((SCHEMAS / f"{name.replace(' ', '_')}.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(outputs[name], schema, cls=jsonschema.Draft202012Validator)


def test_store_delete_removes_what_its_dry_run_lists_and_empty_trash_deletes_it(outputs: dict[str, Any]) -> None:
    schema = json.loads((SCHEMAS / "store_delete.schema.json").read_text())
    jsonschema.validate(outputs["store delete --dry-run"], schema, cls=jsonschema.Draft202012Validator)
    dry, done = outputs["store delete --dry-run"], outputs["store delete"]
    assert [e["episode_id"] for e in dry["episodes"]] == [e["episode_id"] for e in done["episodes"]]
    assert len(done["episodes"]) == 1 and dry["dry_run"] and not done["dry_run"]
    assert outputs["store empty-trash"]["deleted"]


def test_store_info_by_policy_has_the_policy_shape_of_the_store_info_schema(outputs: dict[str, Any]) -> None:
    schema = json.loads((SCHEMAS / "store_info.schema.json").read_text())
    jsonschema.validate(outputs["store info --by policy"], schema, cls=jsonschema.Draft202012Validator)
    assert {r["purpose"] for r in outputs["store info --by policy"]} == {"training"}
    assert all("design_id" in r for r in outputs["store info"])


def test_export_of_a_robot_has_the_robot_shape_of_the_export_schema(outputs: dict[str, Any]) -> None:
    schema = json.loads((SCHEMAS / "export.schema.json").read_text())
    jsonschema.validate(outputs["export robot"], schema, cls=jsonschema.Draft202012Validator)
    assert outputs["export robot"]["format"] == "urdf" and Path(outputs["export robot"]["path"]).is_file()


def test_a_schema_refuses_an_output_of_another_shape(outputs: dict[str, Any]) -> None:
    schema = json.loads((SCHEMAS / "collect.schema.json").read_text())
    wrong = {k: v for k, v in outputs["collect"].items() if k != "episode_ids"}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(wrong, schema, cls=jsonschema.Draft202012Validator)


@pytest.mark.parametrize("name", sorted(commands()))
def test_docs_cli_names_every_command_and_flag(name: str) -> None:
    doc = (ROOT / "docs" / "cli.md").read_text()
    match = re.search(rf"^### `sgmorph {re.escape(name)}`$(.*?)(?=^##)", doc + "\n##", re.M | re.S)
    assert match, f"docs/cli.md has no section for sgmorph {name}"
    flags = {flag for p in commands()[name].params if p.name != "debug" for flag in (*p.opts, *p.secondary_opts)
             if flag.startswith("--")}
    missing = sorted(f for f in flags if f"`{f}" not in match[1])
    assert not missing, f"docs/cli.md, sgmorph {name}: {missing}"

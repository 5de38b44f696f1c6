"""Provenance, purpose and editing a store: every batch records
its policy, seed, version, command line and device; evaluation episodes stay out of training
unless asked for; `collect --no-store` writes nothing; `store delete` lists, removes into the
trash and `store info` and a query agree; `store models` and `store proposals` list the registry
in tables that fit 80 columns, and whole with --json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sgmorph.collect import RandomPolicy, collect
from sgmorph.errors import StoreError
from sgmorph.morphology import get_morphology
from sgmorph.nn.checkpoint import save_checkpoint
from sgmorph.rl.training import family_replay
from sgmorph.store import PURPOSES, Store, validate
from sgmorph.store.provenance import batch_provenance
from sgmorph_cli.app import app
from tests.test_store_identity import tree

HC4, HC2 = get_morphology("halfcheetah", "hc4"), get_morphology("halfcheetah", "hc2")


def table_lines(text: str) -> list[str]:
    lines = [line for line in text.splitlines() if line[:1] in "┏┃┡│└"]
    assert lines, text
    return lines


def cli(*args: str, code: int = 0) -> str:
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == code, result.output
    return result.stdout if "--json" in args and code == 0 else result.output


def provenances(store: Store, where: str = "true") -> list[dict]:
    return [json.loads(r["provenance"]) for r in store.query(f"SELECT provenance FROM episodes WHERE {where}")]


@pytest.fixture
def mixed(tmp_path: Path) -> Store:
    """hc4: a training batch of 2 and an evaluation batch of 2 random episodes; hc2: 3 training."""
    store = Store(tmp_path / "store")
    collect(store, HC4, "random", 2, RandomPolicy(HC4.dof, 0), seed=0, max_steps=6)
    collect(store, HC4, "random", 2, RandomPolicy(HC4.dof, 1), seed=10, max_steps=6, purpose="evaluation")
    collect(store, HC2, "random", 3, RandomPolicy(HC2.dof, 2), seed=20, max_steps=6, flush_every=2)
    return store


def test_every_batch_records_policy_seed_version_command_and_device(mixed: Store) -> None:
    import sgmorph

    for p in provenances(mixed):
        assert p["policy"] == {"kind": "random"}
        assert p["seed"] in (0, 10, 20) and p["sgmorph_version"] == sgmorph.__version__
        assert isinstance(p["command_line"], str) and p["command_line"]
        assert p["host"]["device"] == "cpu" and p["host"]["name"]
        assert p["purpose"] in PURPOSES
    assert sorted(p["purpose"] for p in provenances(mixed, "morphology = 'hc4'")) == ["evaluation"] * 2 + ["training"] * 2
    imported = batch_provenance({"content_hash": "sha256:abc", "importer": "sgmorph import"}, "recorded")
    assert imported["policy"] == {"kind": "import", "file_hash": "sha256:abc", "recorded_as": "recorded"}
    with pytest.raises(StoreError, match="purpose must be one of training, evaluation"):
        batch_provenance({"purpose": "testing"}, "random")


def test_training_reads_the_training_episodes_unless_asked(mixed: Store) -> None:
    steps = {r["p"]: r["n"] for r in mixed.query(
        "SELECT coalesce(json_extract_string(provenance, '$.purpose'), 'training') AS p, sum(num_steps)::BIGINT AS n "
        "FROM episodes WHERE morphology = 'hc4' GROUP BY ALL")}
    assert len(mixed.load_transitions("halfcheetah", "hc4")) == steps["training"]
    assert len(mixed.load_transitions("halfcheetah", "hc4", purpose="evaluation")) == steps["evaluation"]
    assert len(mixed.load_transitions("halfcheetah", "hc4", purpose=None)) == steps["training"] + steps["evaluation"]
    assert mixed.start_states("halfcheetah", "hc4")[0].shape[0] == 2
    assert mixed.start_states("halfcheetah", "hc4", purpose=None)[0].shape[0] == 4
    only, _ = family_replay(mixed, "halfcheetah", ["hc4"])
    every, _ = family_replay(mixed, "halfcheetah", ["hc4"], purpose=None)
    assert (len(only), len(every)) == (steps["training"], steps["training"] + steps["evaluation"])


def test_an_episode_stored_without_a_purpose_counts_as_training(tmp_path: Path) -> None:
    from sgmorph.store.loading import purposes
    import pyarrow as pa

    assert purposes(pa.chunked_array([['{"command": "collect"}', '{"purpose": "evaluation"}']])) == [
        "training", "evaluation"]


def test_store_info_groups_by_policy(mixed: Store) -> None:
    rows = json.loads(cli("store", "info", "--by", "policy", "--store", str(mixed.root), "--json"))
    got = {(r["morphology"], r["policy"], r["purpose"]): r["episodes"] for r in rows}
    assert got == {("hc2", "random", "training"): 3, ("hc4", "random", "evaluation"): 2,
                   ("hc4", "random", "training"): 2}
    table = cli("store", "info", "--by", "policy", "--store", str(mixed.root))
    assert "evaluation" in table and all(len(line) <= 80 for line in table_lines(table))
    cli("store", "info", "--by", "colour", "--store", str(mixed.root), code=2)


def test_collect_no_store_writes_nothing(tmp_path: Path, mixed: Store) -> None:
    before = tree(mixed.root)
    out = json.loads(cli("collect", "--env", "halfcheetah", "--morphology", "hc4", "--episodes", "2", "--max-steps", "4",
                         "--no-store", "--store", str(mixed.root), "--json"))
    assert out["stored"] is False and out["episodes"] == 2 and out["episode_ids"] == []
    assert tree(mixed.root) == before
    cli("collect", "--env", "halfcheetah", "--morphology", "hc4", "--no-store", "--store", str(tmp_path / "none"),
        "--max-steps", "4")
    assert not (tmp_path / "none").exists()
    out = cli("collect", "--env", "halfcheetah", "--morphology", "hc4", "--purpose", "testing", "--store",
              str(mixed.root), code=2)
    assert "--purpose" in out and tree(mixed.root) == before


def count(store: Store) -> int:
    return int(Store(store.root).query("SELECT count(*) AS n FROM episodes")[0]["n"])


def info_episodes(store: Store) -> int:
    return sum(r["episodes"] for r in json.loads(cli("store", "info", "--store", str(store.root), "--json")))


def test_delete_lists_with_dry_run_then_moves_whole_batches_to_the_trash(mixed: Store) -> None:
    where = "json_extract_string(provenance, '$.purpose') = 'evaluation'"
    before = tree(mixed.root)
    listed = json.loads(cli("store", "delete", "--where", where, "--dry-run", "--store", str(mixed.root), "--json"))
    assert len(listed["episodes"]) == 2 and {e["morphology"] for e in listed["episodes"]} == {"hc4"}
    assert tree(mixed.root) == before
    out = cli("store", "delete", "--where", where, "--store", str(mixed.root))
    assert "removed 2 episodes" in out and all(len(line) <= 80 for line in table_lines(out))
    assert count(mixed) == info_episodes(mixed) == 5
    trash = sorted(p.relative_to(mixed.root / "trash") for p in (mixed.root / "trash").rglob("*.parquet"))
    assert [p.parts[0] for p in trash] == ["episodes", "morphologies", "steps"]  # the trash reads as a store
    assert len(Store(mixed.root).load_transitions("halfcheetah", "hc4", purpose=None)) == 12
    assert validate(Store(mixed.root)).ok


def test_delete_rewrites_a_batch_without_the_chosen_episodes(mixed: Store) -> None:
    ids = [r["episode_id"] for r in mixed.query("SELECT episode_id FROM episodes WHERE morphology = 'hc2' ORDER BY ALL")]
    assert len(ids) == 3  # a batch of 2 and a batch of 1
    report = json.loads(cli("store", "delete", "--where", f"episode_id = '{ids[0]}'", "--store", str(mixed.root), "--json"))
    assert len(report["rewritten"]) == 1 and len(report["moved"]) == 2
    store = Store(mixed.root)
    left = [r["episode_id"] for r in store.query("SELECT episode_id FROM episodes WHERE morphology = 'hc2' ORDER BY ALL")]
    assert left == ids[1:]
    assert count(store) == info_episodes(store) == 6
    assert len(store.load_transitions("halfcheetah", "hc2")) == 12
    assert validate(store).ok
    trashed = Store(mixed.root / "trash")  # the removed episode is there, with the one kept
    assert ids[0] in {r["episode_id"] for r in trashed.query("SELECT episode_id FROM episodes")}
    assert json.loads(cli("store", "empty-trash", "--store", str(mixed.root), "--json"))["deleted"]
    assert not (mixed.root / "trash").exists()
    assert count(Store(mixed.root)) == 6


def test_delete_refuses_bad_sql_and_writes_nothing(mixed: Store) -> None:
    before = tree(mixed.root)
    for where in ("no_such_column = 1", "true; DROP TABLE episodes", ""):
        out = cli("store", "delete", "--where", where, "--store", str(mixed.root), code=1)
        assert len(out.strip().splitlines()) == 1 and "Traceback" not in out
    assert tree(mixed.root) == before
    assert json.loads(cli("store", "delete", "--where", "false", "--store", str(mixed.root), "--json"))["episodes"] == []


def test_store_models_and_proposals(mixed: Store) -> None:
    root = mixed.root
    save_checkpoint(root / "checkpoints" / "g1", {"w": torch.zeros(2)},
                    {"family": "halfcheetah", "iterations": 40, "device": "cpu", "parent": None})
    first = mixed.register_model({"kind": "generalist", "path": "checkpoints/g1", "family": "halfcheetah", "device": "cpu"})
    save_checkpoint(root / "checkpoints" / "g2", {"w": torch.ones(2)},
                    {"family": "halfcheetah", "iterations": 7, "parent": first, "interrupted": True})
    mixed.register_model({"kind": "generalist", "path": "checkpoints/g2", "family": "halfcheetah", "interrupted": True,
                          "device": "cuda:0 (NVIDIA H100 80GB HBM3, a long device name)"})
    rows = json.loads(cli("store", "models", "--store", str(root), "--json"))
    assert [(r["parent"], r["iterations"], r["interrupted"]) for r in rows] == [(None, 40, False), (first, 7, True)]
    assert rows[1]["device"].endswith("a long device name)")
    table = cli("store", "models", "--store", str(root))
    lines = table_lines(table)
    assert all(len(line) <= 80 for line in lines)
    columns = ("model", "kind", "iters", "stopped", "created", "family", "parent", "device")
    shown = [h for h in columns if h in lines[1]]
    assert shown[:5] == list(columns[:5]) and all(rows[k]["model_id"] in table for k in (0, 1))
    left_out = [h for h in columns if h not in shown]
    assert not left_out or f"not shown in 80 columns: {', '.join(left_out)}" in " ".join(table.split())
    design = np.full(HC4.design_space.dim, 0.4)
    mixed.append_proposals([{"rank": k + 1, "family": "halfcheetah", "morphology": m, "dof": 4, "design": design,
                             "params": {}, "score": s, "model_id": first, "selected": k == 1}
                            for k, (m, s) in enumerate([("hc4", 3.0), ("hc4", 2.5), ("hc4", -1.0)])])
    sets = json.loads(cli("store", "proposals", "--store", str(root), "--json"))
    assert len(sets) == 1 and sets[0]["designs"] == 3 and sets[0]["model_id"] == first
    assert (sets[0]["best_score"], sets[0]["worst_score"], sets[0]["selected"]) == (3.0, -1.0, "hc4 rank 2")
    table = cli("store", "proposals", "--store", str(root))
    assert "hc4 rank 2" in table and all(len(line) <= 80 for line in table_lines(table))
    empty = Store(root.parent / "empty")
    collect(empty, HC2, "random", 1, RandomPolicy(HC2.dof, 0), seed=0, max_steps=3)
    assert "holds no models" in cli("store", "models", "--store", str(empty.root))
    assert "holds no proposals" in cli("store", "proposals", "--store", str(empty.root))


def test_a_private_store_records_the_host_as_a_hash_and_no_folders(tmp_path: Path) -> None:
    import platform

    root = tmp_path / "lab" / "store"
    out = json.loads(cli("store", "settings", "--provenance", "private", "--store", str(root), "--json"))
    assert out == {"provenance": "private"}
    cli("collect", "--env", "halfcheetah", "--morphology", "hc2", "--episodes", "1", "--max-steps", "3",
        "--seed", "0", "--store", str(root))
    store = Store(root)
    collect(store, HC2, "random", 1, RandomPolicy(HC2.dof, 0), seed=0, max_steps=3)
    (p, q) = provenances(store)
    for rec in (p, q):
        assert rec["host"]["name"].startswith("sha256:") and platform.node() not in json.dumps(rec)
        assert str(tmp_path) not in json.dumps(rec) and "lab" not in rec["command_line"]
    from sgmorph.store.provenance import private

    line = private({"command_line": "/home/ada/.venv/bin/sgmorph import /home/ada/runs/a.csv --out=~/x.png -n 2",
                    "source_path": "/home/ada/runs/a.csv", "host": {"name": "ada-laptop"}})
    assert line["command_line"] == "sgmorph import a.csv --out=x.png -n 2" and line["source_path"] == "a.csv"
    assert json.loads(cli("store", "settings", "--store", str(root), "--json")) == {"provenance": "private"}
    cli("store", "settings", "--provenance", "everything", "--store", str(root), code=2)
    full = Store(tmp_path / "full")
    collect(full, HC2, "random", 1, RandomPolicy(HC2.dof, 0), seed=0, max_steps=3)
    assert provenances(full)[0]["host"]["name"] == platform.node()

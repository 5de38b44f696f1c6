"""Every table of the store commands and of sweep at 80 columns (what a pipe gets): each header whole, each
id whole and the same as --json has it, the columns left out named; long descriptive values
are what gets cut."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sgmorph.collect import RandomPolicy, collect
from sgmorph.morphology import get_morphology
from sgmorph.nn.checkpoint import save_checkpoint
from sgmorph.store import Store
from sgmorph_cli.app import app
from sgmorph_cli.output import fitted_table, is_id

HC4, HC2 = get_morphology("halfcheetah", "hc4"), get_morphology("halfcheetah", "hc2")


def run(*args: str) -> str:
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return result.stdout


def tables(text: str) -> list[tuple[list[str], list[list[str]], str]]:
    """(headers, rows of cells, the text after the table) of each table in `text`."""
    out: list[tuple[list[str], list[list[str]], str]] = []
    lines = text.splitlines()
    for k, line in enumerate(lines):
        if line.startswith("┃"):
            headers = [h.strip() for h in line.strip("┃").split("┃")]
            rows, end = [], k + 2
            while end < len(lines) and lines[end].startswith("│"):
                rows.append([c.strip() for c in lines[end].strip("│").split("│")])
                end += 1
            out.append((headers, rows, "\n".join(lines[end + 1:end + 3])))
    assert out, text
    return out


def check(text: str, columns: list[str], values: dict[str, set[str]]) -> list[str]:
    """Assert each table of `text` fits 80 columns, shows whole headers of `columns` and whole
    ids (each one of `values[header]`), and names the columns it leaves out; return those."""
    hidden: list[str] = []
    for headers, rows, after in tables(text):
        assert all(len(line) <= 80 for line in text.splitlines()), text
        assert set(headers) <= set(columns), (headers, columns)  # no header cut
        left_out = [c for c in columns if c not in headers]
        if left_out:
            assert "not shown in 80 columns: " + ", ".join(left_out) in " ".join(after.split()), after
        hidden += left_out
        for k, header in enumerate(headers):
            if is_id(header):
                for row in rows:
                    assert row[k] in values[header], (header, row[k])
    return hidden


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    root = tmp_path_factory.mktemp("tables") / "store"
    store = Store(root)
    collect(store, HC4, "random", 2, RandomPolicy(HC4.dof, 0), seed=0, max_steps=5)
    collect(store, HC2, "random", 2, RandomPolicy(HC2.dof, 1), seed=1, max_steps=5, purpose="evaluation")
    save_checkpoint(root / "checkpoints" / "g1", {"w": torch.zeros(2)},
                    {"family": "halfcheetah", "iterations": 40, "device": "cpu", "parent": None})
    first = store.register_model({"kind": "generalist", "path": "checkpoints/g1", "family": "halfcheetah"})
    save_checkpoint(root / "checkpoints" / "g2", {"w": torch.ones(2)},
                    {"family": "halfcheetah", "iterations": 7, "parent": first, "interrupted": True})
    store.register_model({"kind": "generalist", "path": "checkpoints/g2", "family": "halfcheetah", "interrupted": True,
                          "device": "cuda:0 (NVIDIA H100 80GB HBM3)"})
    design = np.full(HC4.design_space.dim, 0.4)
    store.append_proposals([{"rank": k + 1, "family": "halfcheetah", "morphology": "hc4", "dof": 4, "design": design,
                             "params": {}, "score": s, "model_id": first, "selected": k == 0}
                            for k, s in enumerate([3.0, 2.5])])
    return store


def test_store_info_and_query_tables_keep_ids_and_headers_whole(store: Store) -> None:
    root = str(store.root)
    rows = json.loads(run("store", "info", "--store", root, "--json"))
    columns = [c for c in rows[0] if c not in ("family", "morphology")]
    hidden = check(run("store", "info", "--store", root), columns, {"design_id": {r["design_id"] for r in rows}})
    assert "design_id" not in hidden
    rows = json.loads(run("store", "info", "--by", "policy", "--store", root, "--json"))
    check(run("store", "info", "--by", "policy", "--store", root), [c for c in rows[0] if c not in ("family", "morphology")],
          {"model_id": {r["model_id"] or "" for r in rows}})
    sql = "SELECT episode_id, batch, design_id, provenance, family, morphology, \"return\" FROM episodes"
    rows = json.loads(run("store", "query", sql, "--store", root, "--json"))
    ids = {c: {str(r[c]) for r in rows} for c in ("episode_id", "batch", "design_id", "family", "morphology")}
    hidden = check(run("store", "query", sql, "--store", root), list(rows[0]), ids)
    assert not {"episode_id", "batch", "design_id"} & set(hidden)


def test_store_models_proposals_and_delete_tables_keep_ids_whole(store: Store) -> None:
    root = str(store.root)
    models = json.loads(run("store", "models", "--store", root, "--json"))
    ids = {m["model_id"] for m in models}
    columns = ["model", "kind", "iters", "stopped", "created", "family", "parent", "device"]
    hidden = check(run("store", "models", "--store", root), columns,
                   {"model": ids, "parent": ids | {""}, "family": {"halfcheetah"}})
    assert "model" not in hidden
    sets = json.loads(run("store", "proposals", "--store", root, "--json"))
    columns = ["set", "selected", "designs", "best", "worst", "created", "model"]
    assert "selected" not in check(run("store", "proposals", "--store", root), columns, {"set": {s["proposal_set"] for s in sets}, "model": ids})
    listed = json.loads(run("store", "delete", "--where", "true", "--dry-run", "--store", root, "--json"))["episodes"]
    values = {c: {str(e[c]) for e in listed} for c in ("family", "morphology", "episode_id", "design_id")}
    hidden = check(run("store", "delete", "--where", "true", "--dry-run", "--store", root), list(listed[0]), values)
    assert "episode_id" not in hidden


def test_fitted_table_cuts_descriptions_before_it_leaves_columns_out() -> None:
    from rich.console import Console

    console = Console(width=80, record=True, file=open("/dev/null", "w"))
    row = ["m1798137170770029974-643799bf", "a long description " * 4, "7"]
    console.print(fitted_table(["model", "note", "iters"], [row], 80))
    text = console.export_text()
    assert row[0] in text and "a long description" in text and "…" in text and "not shown" not in text
    hidden = check(text, ["model", "note", "iters"], {"model": {row[0]}})
    assert hidden == []


def test_the_sweep_table_keeps_run_ids_whole() -> None:
    from types import SimpleNamespace

    from rich.console import Console

    from sgmorph_cli.sweep_cmd import runs_table

    def table(run: str) -> tuple[str, list[str]]:
        statuses = [SimpleNamespace(run_id=f"{run}-s{k}", state="failed", cycle=0, cycles=50, episodes=0, best=None,
                                    skipped=False, error="/home/someone/runs/coadapt.json: not a co-adaptation run " * 2)
                    for k in range(2)]
        console = Console(width=80, record=True, file=open("/dev/null", "w"))
        console.print(runs_table(statuses, "sweep"))
        text = console.export_text()
        columns = ["run", "state", "cycle", "episodes", "best so far", "note"]
        return text, check(text, columns, {"run": {s.run_id for s in statuses}})

    text, hidden = table("halfcheetah-random-tiny~1b0906b6")
    assert hidden == [] and "…" in text  # the note is what is cut
    assert table("multiped-stairs-sgmorph-paper~1b0906b6")[1] == ["note"]  # no room for it next to a long id

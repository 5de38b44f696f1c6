"""Merge, delete and family files that meet in one store keep it whole: a merge whose family
spec disagrees with DST's on any graph, and a family file that extends a built-in's name, are
refused with the store byte-identical, and `store validate` reports such stores built by hand;
a deleted batch stays deleted through merges unless --include-deleted brings it back, and
the trash restores every batch after repeated deletes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from typer.testing import CliRunner

from sgmorph.morphology import get_morphology, load_family_file
from sgmorph.store import Store, validate
from sgmorph.store.merge import merge
from sgmorph_cli.app import app
from tests.test_store_identity import family_copy, one_line_refusal, tree
from tests.test_store_merge import episodes


def cli(*args: str, code: int = 0) -> str:
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == code, result.output
    return result.stdout if "--json" in args and code == 0 else result.output


def hc2_mount(value: float):
    def change(spec: dict[str, Any]) -> None:
        entry = next(m for m in spec["morphologies"] if m["id"] == "hc2")
        next(n for n in entry["nodes"] if n["name"] == "fthigh")["mount"] = value
    return change


def write(store: Store, family_file: Path, graph: str, seed: int, batches: int = 1, count: int = 2) -> None:
    m = load_family_file(family_file).morphology(graph)
    for b in range(batches):
        store.write_episodes(m, m.design_space.sample(seed=seed + b), episodes(m.dof, count, 10 * seed + b))


def test_a_merge_whose_spec_disagrees_on_a_graph_without_episodes_is_refused(tmp_path: Path) -> None:
    """Reproduction 1: A holds mycheetah/hc2; B only mycheetah/hc4, from a copy whose hc2 has
    fthigh.mount 0.2 instead of 1.0."""
    ours, theirs = family_copy(tmp_path / "f1", "mycheetah"), family_copy(tmp_path / "f2", "mycheetah", hc2_mount(0.2))
    a, b = Store(tmp_path / "a"), Store(tmp_path / "b")
    write(a, ours, "hc2", 0)
    write(b, theirs, "hc4", 1)
    before = tree(a.root)
    out = cli("store", "merge", str(b.root), "--store", str(a.root), code=1)
    one_line_refusal(out, "mycheetah/hc2: fthigh.mount is 0.2 here but 1.0 in the store", "new id")
    assert tree(a.root) == before
    collected = cli("collect", "--env", str(theirs), "--morphology", "hc4", "--episodes", "1", "--max-steps", "3",
                    "--store", str(a.root), code=1)  # the message collect gives
    assert collected.strip().split(": ", 1)[1].split(" in the store")[0] == out.strip().split(": ", 2)[2].split(
        " in the store")[0]
    assert tree(a.root) == before
    # built by hand, as the merge used to leave it: validate reports it
    for table in ("morphologies", "episodes", "steps"):
        shutil.copytree(b.root / table / "family=mycheetah" / "morphology=hc4",
                        a.root / table / "family=mycheetah" / "morphology=hc4")
    report = validate(Store(a.root))
    assert not report.ok
    assert any("mycheetah/hc2: fthigh.mount" in p for p in report.problems), report.problems
    out = cli("store", "validate", "--store", str(a.root), code=1)
    assert "mycheetah/hc2: fthigh.mount" in out
    # the repair: delete the episodes collected with that spec; its morphologies file goes with them
    cli("store", "delete", "--where", "morphology = 'hc4'", "--store", str(a.root))
    assert validate(Store(a.root)).ok
    assert cli("envs", "--env", "mycheetah", "--store", str(a.root))


def test_a_family_file_that_changes_a_stored_graph_without_episodes_is_refused(tmp_path: Path) -> None:
    """The store's spec says hc2's front leg is at 1.0 although only hc4 has episodes: a file
    that moves it is refused, for any of its graphs, before anything is written."""
    root = tmp_path / "store"
    write(Store(root), family_copy(tmp_path / "f1", "mycheetah"), "hc4", 0)
    before = tree(root)
    moved = family_copy(tmp_path / "f2", "mycheetah", hc2_mount(0.2))
    out = cli("collect", "--env", str(moved), "--morphology", "hc4", "--episodes", "1", "--max-steps", "3",
              "--store", str(root), code=1)
    one_line_refusal(out, "mycheetah/hc2: fthigh.mount is 0.2 here but 1.0 in the store", "new id")
    assert tree(root) == before


def test_a_damaged_destination_is_refused_before_the_merge_writes(tmp_path: Path) -> None:
    ours = family_copy(tmp_path / "f1", "mycheetah")
    a, b = Store(tmp_path / "a"), Store(tmp_path / "b")
    write(a, ours, "hc2", 0)
    write(b, ours, "hc4", 1)
    (path,) = (a.root / "steps").rglob("*.parquet")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    before = tree(a.root)
    out = cli("store", "merge", str(b.root), "--store", str(a.root), code=1)
    one_line_refusal(out, str(path))
    assert tree(a.root) == before


def test_a_family_file_that_extends_a_builtin_name_is_refused(tmp_path: Path) -> None:
    """Reproduction 3: a file keeping the name halfcheetah that adds a graph hc7."""
    def add_hc7(spec: dict[str, Any]) -> None:
        hc4 = next(m for m in spec["morphologies"] if m["id"] == "hc4")
        spec["morphologies"].append({**hc4, "id": "hc7"})

    def drop_hc6(spec: dict[str, Any]) -> None:
        spec["morphologies"] = [m for m in spec["morphologies"] if m["id"] != "hc6"]

    root = tmp_path / "store"
    cli("collect", "--env", "halfcheetah", "--morphology", "hc2", "--episodes", "1", "--max-steps", "3",
        "--store", str(root))
    before = tree(root)
    extra = family_copy(tmp_path / "fam", "halfcheetah", add_hc7).rename(tmp_path / "fam" / "hc_extra.json")
    for change, graph, words in ((add_hc7, "hc7", "adds the graph 'hc7'"), (drop_hc6, "hc4", "lacks the graph 'hc6'")):
        path = family_copy(tmp_path / "fam", "halfcheetah", change).rename(tmp_path / "fam" / f"hc_{graph}.json")
        out = cli("collect", "--env", str(path), "--morphology", graph, "--episodes", "1", "--max-steps", "3",
                  "--store", str(root), code=1)
        one_line_refusal(out, words, "sgmorph's built-in halfcheetah", "needs a new name")
        assert tree(root) == before
    # built by hand (written past the check): validate reports it
    store = Store(root)
    write(store, extra, "hc7", 3)
    report = validate(Store(root))
    assert any("adds the graph 'hc7'" in p for p in report.problems), report.problems
    assert cli("store", "validate", "--store", str(root), code=1)


def ids(root: Path) -> set[str]:
    return {r["episode_id"] for r in Store(root).query("SELECT episode_id FROM episodes")}


def test_a_deleted_batch_stays_deleted_through_merges(tmp_path: Path) -> None:
    """Reproduction 2: delete hc4, merge a source that still holds it; partly delete a batch of
    hc2, merge again; then delete everything; restore it all from the trash."""
    a = Store(tmp_path / "a")
    for graph, seed in (("hc4", 0), ("hc2", 5)):
        m = get_morphology("halfcheetah", graph)
        for b in range(2):
            a.write_episodes(m, m.design_space.sample(seed=seed + b), episodes(m.dof, 2, 10 * seed + b))
    backup = Store(tmp_path / "backup")
    merge([a], backup)
    everything = ids(a.root)
    cli("store", "delete", "--where", "morphology = 'hc4'", "--store", str(a.root))
    one = sorted(ids(a.root))[0]
    cli("store", "delete", "--where", f"episode_id = '{one}'", "--store", str(a.root))  # a batch rewritten
    left = ids(a.root)
    assert len(left) == 3
    report = json.loads(cli("store", "merge", str(backup.root), "--store", str(a.root), "--json"))
    assert (report["batches"], report["skipped_deleted"], report["skipped_batches"]) == (0, 3, 1)
    assert ids(a.root) == left
    out = cli("store", "merge", str(backup.root), "--store", str(a.root))
    assert "3 batches it deleted left out (--include-deleted brings them back)" in out
    assert ids(a.root) == left and validate(Store(a.root)).ok
    report = json.loads(cli("store", "merge", str(backup.root), "--store", str(a.root), "--include-deleted", "--json"))
    assert report["restored"] == 3 and report["episodes"] == 6
    assert ids(a.root) == everything  # the rewrite that kept the rest of hc2's batch is retired
    assert validate(Store(a.root), fix=True).ok and ids(a.root) == everything
    cli("store", "delete", "--where", "true", "--store", str(a.root))  # the trash holds these files already
    assert ids(a.root) == set() and validate(Store(a.root)).ok
    cli("store", "merge", str(a.root / "trash"), "--store", str(a.root), "--include-deleted")  # the restore recipe
    assert ids(a.root) == everything and validate(Store(a.root)).ok


def test_a_trash_name_taken_by_other_bytes_refuses_the_whole_delete(tmp_path: Path) -> None:
    a = Store(tmp_path / "a")
    m = get_morphology("halfcheetah", "hc2")
    for b in range(3):
        a.write_episodes(m, m.design_space.sample(seed=b), episodes(m.dof, 2, b))
    last = sorted((a.root / "steps").rglob("*.parquet"))[-1]
    taken = a.root / "trash" / last.relative_to(a.root)
    taken.parent.mkdir(parents=True)
    taken.write_bytes(b"another file")
    before = tree(a.root)
    out = cli("store", "delete", "--where", "true", "--store", str(a.root), code=1)
    one_line_refusal(out, str(taken), "exists already with other content", "nothing was deleted")
    assert tree(a.root) == before
    assert len(ids(a.root)) == 6 and np.all([validate(Store(a.root)).ok])


DELETER = """
import sys
from sgmorph.store import Store
from sgmorph.store.edit import delete
delete(Store(sys.argv[1]), sys.argv[2])
"""


def killed(root: Path, where: str, moment: str) -> None:
    """Run a delete in a process of its own and SIGKILL it as soon as a delete record named
    `*<moment>` appears (".pending": planned, not committed; ".json": committed)."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-c", DELETER, str(root), where], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300  # a loaded machine can take long to start Python
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if (root / "deletions").is_dir() and any(p.name.endswith(moment) for p in (root / "deletions").iterdir()):
                break
            time.sleep(0.001)
        assert proc.poll() is None, f"the delete finished before it could be killed: {proc.stderr.read()!r}"  # type: ignore[union-attr]
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)


def test_a_delete_killed_with_sigkill_is_all_or_nothing(tmp_path: Path) -> None:
    """A delete that rewrites 12 batch files and moves 36 whole ones, killed for real once it
    has planned and once it has committed: readers see the store before it or after it, and
    `validate --fix` rolls back the first (no file left of it) and finishes the second (the
    removed episodes in the trash)."""
    template = Store(tmp_path / "template")
    m = get_morphology("halfcheetah", "hc2")
    for b in range(48):
        template.write_episodes(m, m.design_space.sample(seed=b), episodes(m.dof, 2, b, steps=100))
    everything = ids(template.root)
    where = "episode_id LIKE '%-0000' OR batch < (SELECT quantile_disc(batch, 0.75) FROM episodes)"
    after = everything - {r["episode_id"] for r in template.query(f"SELECT episode_id FROM episodes WHERE {where}")}
    assert 0 < len(after) < len(everything)
    for moment, want in ((".pending", everything), (".json", after)):
        root = tmp_path / f"killed{moment}"
        shutil.copytree(template.root, root)
        killed(root, where, moment)
        assert ids(root) == want
        report = validate(Store(root))
        assert report.ok and (report.leftovers if want == after else True)  # killed amid its moves
        fixed = validate(Store(root), fix=True)
        assert fixed.ok and not fixed.leftovers and ids(root) == want
        assert not any(p.name.endswith(".pending") for p in (root / "deletions").iterdir())  # rolled back or committed
        trashed = ids(root / "trash") if (root / "trash" / "episodes").is_dir() else set()
        assert everything - after <= trashed if want == after else trashed == set()
        assert tree(root / "episodes") == tree(template.root / "episodes") or want == after


def test_a_store_set_private_keeps_private_provenance_of_what_is_merged_into_it(tmp_path: Path) -> None:
    import platform

    a = Store(tmp_path / "home" / "ada" / "runs")
    m = get_morphology("halfcheetah", "hc2")
    batch = episodes(m.dof, 2, 0)
    for ep in batch:
        ep.provenance = {"source_path": str(tmp_path / "home" / "ada" / "data.csv")}
    a.write_episodes(m, m.design_space.sample(seed=0), batch)
    shared = tmp_path / "shared"
    cli("store", "settings", "--provenance", "private", "--store", str(shared))
    merge([a], Store(shared))
    rows = [json.loads(r["provenance"]) for r in Store(shared).query("SELECT provenance FROM episodes")]
    assert len(rows) == 2 and all(r["host"]["name"].startswith("sha256:") and r["source_path"] == "data.csv"
                                  for r in rows)
    assert platform.node() not in json.dumps(rows) and str(tmp_path) not in json.dumps(rows)
    assert validate(Store(shared)).ok
    before = tree(shared)
    again = merge([a], Store(shared))
    assert (again.batches, again.skipped_batches) == (0, 1) and tree(shared) == before

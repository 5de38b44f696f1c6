"""Experience store: write/read round-trips, plain readers, filters, schemas, validation."""

from __future__ import annotations

import json
import random
import subprocess
import sys
import tempfile
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sgmorph.errors import StoreError
from sgmorph.morphology import design_id, get_morphology
from sgmorph.morphology.task import CONTROL_DT
from sgmorph.rl.training import NoDataError, family_replay
from sgmorph.store import Episode, Store, compact, validate

CR3 = get_morphology("crawler", "cr3")
HC6 = get_morphology("halfcheetah", "hc6")


def make_episode(n: int, t: int, rng: np.random.Generator, source: str = "sim", stamps: bool = False) -> Episode:
    f = lambda *shape: rng.standard_normal(shape).astype(np.float32)  # noqa: E731
    term = np.zeros(t, bool)
    trunc = np.zeros(t, bool)
    (term if rng.random() < 0.5 else trunc)[-1] = True
    ts = np.arange(t, dtype=np.int64) * 33_333_333 + 1_700_000_000_000_000_000 if stamps else None
    return Episode(f(t, 5), f(t, n, 2), f(t, n), f(t), f(t, 5), f(t, n, 2), term, trunc, ts, source=source,
                   policy="random", seed=int(rng.integers(100)), provenance={"test": True})


def concat(eps: list[Episode], name: str) -> np.ndarray:
    return np.concatenate([getattr(e, name) for e in eps])


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), lengths=st.lists(st.integers(1, 40), min_size=1, max_size=4),
       batches=st.integers(1, 3), stamps=st.booleans())
def test_round_trip(seed: int, lengths: list[int], batches: int, stamps: bool) -> None:
    rng = np.random.default_rng(seed)
    morph = HC6 if seed % 2 else CR3
    design = morph.design_space.sample(seed=rng)
    with tempfile.TemporaryDirectory() as root:
        store = Store(root)
        written, ids = [], []
        for _ in range(batches):
            eps = [make_episode(morph.dof, t, rng, stamps=stamps) for t in lengths]
            ids += store.write_episodes(morph, design, eps)
            written += eps
        t = store.load_transitions(morph.family, morph.id)
        for field, name in [("obs_global", "obs_global"), ("obs_nodes", "obs_nodes"), ("action", "action"),
                            ("reward", "reward"), ("next_obs_global", "next_obs_global"),
                            ("next_obs_nodes", "next_obs_nodes"), ("terminated", "terminated"),
                            ("truncated", "truncated")]:
            np.testing.assert_array_equal(getattr(t, field).numpy(), concat(written, name))
        assert t.obs_global.dtype == torch.float32 and t.terminated.dtype == torch.bool
        np.testing.assert_allclose(t.design.numpy(), np.tile(design, (len(t), 1)).astype(np.float32))
        rows = store.query("SELECT episode_id, num_steps, \"return\", design_id, seed, terminated FROM episodes "
                           "ORDER BY episode_id")
        assert [r["episode_id"] for r in rows] == sorted(ids)
        by_id = dict(zip(ids, written))
        for r in rows:
            ep = by_id[r["episode_id"]]
            assert r["num_steps"] == len(ep) and r["design_id"] == design_id(design)
            assert r["return"] == pytest.approx(ep.episode_return) and r["seed"] == ep.seed
            assert r["terminated"] == bool(ep.terminated[-1])
        stamp_rows = store.query("SELECT timestamp_ns, frame_index FROM steps ORDER BY episode_id, frame_index")
        got = [r["timestamp_ns"] for r in stamp_rows]
        # a simulated episode without a clock of its own is stamped with its simulated time
        simulated = [round(r["frame_index"] * CONTROL_DT * 1e9) for r in stamp_rows]
        assert got == (concat([by_id[i] for i in sorted(ids)], "timestamp_ns").tolist() if stamps else simulated)
        periods = store.query("SELECT DISTINCT json_extract(provenance, '$.control_dt')::DOUBLE AS dt FROM episodes")
        assert periods == [{"dt": CONTROL_DT}]
        g, nodes = store.start_states(morph.family, morph.id)
        np.testing.assert_array_equal(g.numpy(), np.stack([e.obs_global[0] for e in written]))
        np.testing.assert_array_equal(nodes.numpy(), np.stack([e.obs_nodes[0] for e in written]))


def test_plain_readers_get_the_same_rows(tmp_path: Path) -> None:
    """pandas, polars and duckdb in a process that never imports sgmorph read the files."""
    rng = np.random.default_rng(1)
    store = Store(tmp_path)
    store.write_episodes(CR3, CR3.design_space.sample(seed=1), [make_episode(3, 7, rng) for _ in range(2)])
    store.write_episodes(HC6, HC6.design_space.sample(seed=2), [make_episode(6, 5, rng, source="lab")])
    ours = store.query("SELECT episode_id, frame_index, reward, \"action\" FROM steps ORDER BY episode_id, frame_index")
    script = f"""
import json, sys, duckdb, pandas as pd, polars as pl
root = {str(tmp_path)!r}
assert 'sgmorph' not in sys.modules
d = duckdb.sql(f"SELECT episode_id, frame_index, reward, action FROM read_parquet('{{root}}/steps/*/*/*.parquet',"
               " hive_partitioning=true) ORDER BY episode_id, frame_index").fetchall()
p = pd.read_parquet(f"{{root}}/steps/family=crawler/morphology=cr3")
e = pd.read_parquet(f"{{root}}/episodes")
pol = pl.read_parquet(f"{{root}}/steps/family=halfcheetah/morphology=hc6/*.parquet")
print(json.dumps({{"duckdb": [[r[0], r[1], float(r[2]), [float(v) for v in r[3]]] for r in d],
                  "pandas_rows": len(p), "pandas_reward": p.sort_values(["episode_id", "frame_index"]).reward.tolist(),
                  "episodes": sorted(e.episode_id.tolist()), "families": sorted(set(e.family.astype(str))),
                  "polars_rows": pol.height, "polars_action_width": pol["action"].dtype.size}}))
"""
    out = json.loads(subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout)
    assert out["duckdb"] == [[r["episode_id"], r["frame_index"], r["reward"], r["action"]] for r in ours]
    cr3_rewards = [r["reward"] for r in ours if len(r["action"]) == 3]
    assert out["pandas_rows"] == 14 and out["pandas_reward"] == pytest.approx(cr3_rewards)
    assert out["episodes"] == sorted(r["episode_id"] for r in store.query("SELECT episode_id FROM episodes"))
    assert out["families"] == ["crawler", "halfcheetah"]
    assert out["polars_rows"] == 5 and out["polars_action_width"] == 6


def test_filters_by_source_design_and_time(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    store = Store(tmp_path)
    d1, d2 = CR3.design_space.sample(2, seed=3)
    store.write_episodes(CR3, d1, [make_episode(3, 4, rng, source="sim")])
    middle = store.query("SELECT max(created_at) AS t FROM episodes")[0]["t"]
    store.write_episodes(CR3, d2, [make_episode(3, 6, rng, source="lab"), make_episode(3, 2, rng, source="sim")])
    assert len(store.load_transitions("crawler", "cr3")) == 12
    assert len(store.load_transitions("crawler", "cr3", source="lab")) == 6
    assert len(store.load_transitions("crawler", "cr3", design_ids=[design_id(d1)])) == 4
    later = store.load_transitions("crawler", "cr3", since=middle.value + 1)
    assert len(later) == 8
    np.testing.assert_allclose(later.design.numpy(), np.tile(d2, (8, 1)).astype(np.float32))
    assert len(store.load_transitions("crawler", "cr3", until=middle.value + 1)) == 4
    assert store.start_states("crawler", "cr3", source="sim")[0].shape == (2, 5)
    with pytest.raises(StoreError, match="match the filters"):
        store.load_transitions("crawler", "cr3", source="lab", design_ids=[design_id(d1)])
    with pytest.raises(StoreError, match="no episodes of crawler/cr4"):
        store.load_transitions("crawler", "cr4")


def test_the_generalists_replay_holds_every_stored_design_of_a_family(tmp_path: Path) -> None:
    """The path of training data: Store.load_transitions of each morphology of the family, one
    bucket per (G, ξ), batches drawn from several buckets."""
    rng = np.random.default_rng(3)
    store = Store(tmp_path)
    hc3b = get_morphology("halfcheetah", "hc3b")
    d1, d2 = HC6.design_space.sample(2, seed=1)
    store.write_episodes(HC6, d1, [make_episode(6, 30, rng)])
    store.write_episodes(HC6, d2, [make_episode(6, 10, rng)])
    store.write_episodes(hc3b, hc3b.design_space.sample(seed=1), [make_episode(3, 20, rng)])
    store.write_episodes(CR3, CR3.design_space.sample(seed=1), [make_episode(3, 5, rng)])  # another family
    replay, morphologies = family_replay(store, "halfcheetah")
    assert morphologies == ["hc3b", "hc6"]
    assert sorted((b.key.split("/")[0], len(b)) for b in replay.buckets) == [("hc3b", 20), ("hc6", 10), ("hc6", 30)]
    hc6 = torch.cat([b.reward for b in replay.buckets if b.key.startswith("hc6/")])
    assert torch.equal(hc6.sort().values, store.load_transitions("halfcheetah", "hc6").reward.sort().values)
    batch = replay.sample(8, 3, current=0, rng=random.Random(0), generator=torch.Generator().manual_seed(0))
    assert batch.reward.shape == (24,) and batch.action.shape == (8 * (3 + 6 + 6),)
    assert torch.isin(batch.reward[:8], replay.buckets[0].reward).all()  # the current graph's rows come first
    assert torch.isin(batch.reward, torch.cat([b.reward for b in replay.buckets])).all()
    with pytest.raises(NoDataError, match="no transitions of family 'crawler' for morphologies cr4"):
        family_replay(store, "crawler", ["cr4"])


def test_bad_episodes_write_nothing(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    store = Store(tmp_path)
    bad = make_episode(3, 5, rng)
    bad.action = bad.action[:, :2]
    with pytest.raises(StoreError, match="episode 1: action has shape"):
        store.write_episodes(CR3, CR3.design_space.sample(seed=0), [make_episode(3, 5, rng), bad])
    nan = make_episode(3, 5, rng)
    nan.reward[2] = np.nan
    with pytest.raises(StoreError, match="reward contains NaN"):
        store.write_episodes(CR3, CR3.design_space.sample(seed=0), [nan])
    assert not list(tmp_path.rglob("*.parquet"))


def test_changed_morphology_is_refused(tmp_path: Path) -> None:
    import dataclasses

    rng = np.random.default_rng(5)
    store = Store(tmp_path)
    store.write_episodes(CR3, CR3.design_space.sample(seed=0), [make_episode(3, 3, rng)])
    other = dataclasses.replace(get_morphology("crawler", "cr4"), id="cr3")
    with pytest.raises(StoreError, match=r"crawler/cr3: nodes is .* here but .* in the store .*new id"):
        store.write_episodes(other, other.design_space.sample(seed=0), [make_episode(4, 3, rng)])


def test_models_and_proposals(tmp_path: Path) -> None:
    store = Store(tmp_path)
    assert store.models() == []
    mid = store.register_model({"kind": "generalist", "path": "ckpt/g.pt", "metrics": {"loss": 0.5},
                                "snapshot": store.snapshot(), "iterations": 10})
    [model] = store.models()
    assert model["model_id"] == mid and json.loads(model["extra"]) == {"iterations": 10}
    with pytest.raises(StoreError, match="missing kind"):
        store.register_model({"path": "x"})
    x = CR3.design_space.sample(seed=0)
    pset = store.append_proposals([{"rank": r, "family": "crawler", "morphology": "cr3", "dof": 3,
                                    "design": x.tolist(), "params": CR3.design_space.as_dict(x), "score": 1.0 / r,
                                    "model_id": mid} for r in (1, 2)])
    rows = store.query("SELECT proposal_set, rank, design_id, params FROM proposals ORDER BY rank")
    assert [r["rank"] for r in rows] == [1, 2] and rows[0]["proposal_set"] == pset
    assert rows[0]["design_id"] == design_id(x) and json.loads(rows[0]["params"]) == CR3.design_space.as_dict(x)


def test_summaries_and_snapshot(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    store = Store(tmp_path)
    empty = store.snapshot()
    assert store.summary() == [] and store.morphologies() == []
    eps = [make_episode(3, 4, rng), make_episode(3, 8, rng, source="lab")]
    store.write_episodes(CR3, CR3.design_space.sample(seed=0), eps)
    assert store.snapshot() != empty
    [m] = store.morphologies()
    assert (m["family"], m["morphology"], m["dof"], m["designs"], m["episodes"], m["steps"]) == ("crawler", "cr3", 3, 1, 2, 12)
    [d] = store.designs("crawler", "cr3")
    assert d["sources"] == ["lab", "sim"] and d["best_return"] == pytest.approx(max(e.episode_return for e in eps))
    names = store.query("SELECT observation_nodes_names, action_names FROM morphologies")[0]
    assert names["action_names"] == [f"{n}.action" for n in CR3.graph.nodes]
    assert names["observation_nodes_names"][:2] == [f"{CR3.graph.nodes[0]}.q", f"{CR3.graph.nodes[0]}.qdot"]


def _rewrite(path: Path, table: pa.Table) -> None:
    pq.write_table(table, path)


def test_validation_names_file_and_column(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    store = Store(tmp_path)
    store.write_episodes(CR3, CR3.design_space.sample(seed=0), [make_episode(3, 5, rng) for _ in range(2)])
    store.write_episodes(CR3, CR3.design_space.sample(seed=1), [make_episode(3, 5, rng)])
    store.write_episodes(CR3, CR3.design_space.sample(seed=2), [make_episode(3, 5, rng) for _ in range(2)])
    assert validate(store).ok
    [steps1, steps2, _] = sorted((tmp_path / "steps").rglob("*.parquet"))
    [_, _, eps3] = sorted((tmp_path / "episodes").rglob("*.parquet"))
    t = pq.read_table(steps1)
    _rewrite(steps1, t.set_column(t.schema.get_field_index("reward"), pa.field("reward", pa.float64()),
                                  t["reward"].cast(pa.float64())).replace_schema_metadata(t.schema.metadata))
    e = pq.read_table(eps3)
    _rewrite(eps3, e.set_column(e.schema.get_field_index("num_steps"), e.schema.field("num_steps"),
                                pa.array([5, 6], pa.int64())).replace_schema_metadata(e.schema.metadata))
    t2 = pq.read_table(steps2)
    _rewrite(steps2, t2.drop_columns(["truncated"]).replace_schema_metadata(t2.schema.metadata))
    report = validate(store)
    assert not report.ok
    text = "\n".join(report.problems)
    assert f"{steps1}: column 'reward' has type double, expected float" in text
    assert f"{steps2}: column 'truncated' is missing" in text
    assert f"rows but column 'num_steps' of {eps3.name} sums to 11" in text


def test_unknown_major_version_is_refused(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    store = Store(tmp_path)
    store.write_episodes(CR3, CR3.design_space.sample(seed=0), [make_episode(3, 5, rng)])
    [path] = (tmp_path / "episodes").rglob("*.parquet")
    path.rename(path.with_name(path.name.replace("-v1.", "-v2.")))
    with pytest.raises(StoreError, match="schema version 2.x; this sgmorph reads 1.x"):
        Store(tmp_path).query("SELECT count(*) FROM episodes")
    assert "schema version 2.x" in validate(Store(tmp_path)).problems[0]
    path.with_name(path.name.replace("-v1.", "-v2.")).rename(path)
    t = pq.read_table(path)
    _rewrite(path, t.replace_schema_metadata({**t.schema.metadata, b"sgmorph.schema_version": b"2.0"}))
    with pytest.raises(StoreError, match="episodes schema version 2.0"):
        Store(tmp_path).load_transitions("crawler", "cr3")


def test_leftovers_are_ignored_and_fixed(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    store = Store(tmp_path)
    store.write_episodes(CR3, CR3.design_space.sample(seed=0), [make_episode(3, 5, rng)])
    [steps] = (tmp_path / "steps").rglob("*.parquet")
    [eps] = (tmp_path / "episodes").rglob("*.parquet")
    store.write_episodes(CR3, CR3.design_space.sample(seed=0), [make_episode(3, 7, rng)])
    # A crash between the steps and episodes renames: the newest batch loses its episodes file.
    newest = max((tmp_path / "episodes").rglob("*.parquet"))
    newest.unlink()
    (steps.parent / f".tmp-0123-{steps.name}.partial").write_bytes(b"PAR1 half a file")
    (eps.parent / ".tmp-4567-x.parquet.partial").write_bytes(b"")
    fresh = Store(tmp_path)
    assert len(fresh.load_transitions("crawler", "cr3")) == 5
    assert fresh.query("SELECT count(*) AS n FROM steps")[0]["n"] == 5
    assert duckdb.sql(f"SELECT count(*) FROM read_parquet('{tmp_path}/steps/*/*/*.parquet')").fetchall()[0][0] == 12
    report = validate(fresh)
    assert report.ok and len(report.leftovers) == 3
    assert not validate(fresh, strict=True).ok
    fixed = validate(fresh, fix=True)
    assert fixed.ok and len(fixed.removed) == 3 and not validate(fresh, strict=True).leftovers
    assert len(list(tmp_path.rglob("*.partial"))) == 0


def test_compact_merges_atomically(tmp_path: Path) -> None:
    rng = np.random.default_rng(10)
    store = Store(tmp_path)
    for k in range(5):
        store.write_episodes(CR3, CR3.design_space.sample(seed=k), [make_episode(3, 4 + k, rng) for _ in range(2)])
    store.write_episodes(HC6, HC6.design_space.sample(seed=0), [make_episode(6, 3, rng)])
    before = store.load_transitions("crawler", "cr3")
    ids = store.query("SELECT episode_id FROM episodes ORDER BY ALL")
    report = compact(store)
    assert report.ok and len(report.merged) == 1 and report.files == 5
    assert len(list((tmp_path / "steps" / "family=crawler").rglob("*.parquet"))) == 1
    after = Store(tmp_path)
    assert after.query("SELECT episode_id FROM episodes ORDER BY ALL") == ids
    assert torch.equal(after.load_transitions("crawler", "cr3").obs_nodes, before.obs_nodes)
    assert validate(after).ok
    store.write_episodes(CR3, CR3.design_space.sample(seed=9), [make_episode(3, 2, rng)])
    compact(store)  # compacting a compacted file with a new batch supersedes both
    final = Store(tmp_path)
    assert len(final.load_transitions("crawler", "cr3")) == len(before) + 2 and validate(final).ok


def test_superseded_files_left_by_a_crashed_compaction_are_ignored(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    store = Store(tmp_path)
    for k in range(3):
        store.write_episodes(CR3, CR3.design_space.sample(seed=k), [make_episode(3, 5, rng)])
    old = {p: p.read_bytes() for p in tmp_path.rglob("*-v1.parquet") if "morphologies" not in str(p)}
    compact(store)
    for path, data in old.items():  # as if compaction died before deleting the merged files
        path.write_bytes(data)
    fresh = Store(tmp_path)
    assert fresh.query("SELECT count(*) AS n FROM episodes")[0]["n"] == 3
    assert len(fresh.load_transitions("crawler", "cr3")) == 15
    report = validate(fresh)
    assert report.ok and len(report.leftovers) == 6
    store.write_episodes(CR3, CR3.design_space.sample(seed=5), [make_episode(3, 1, rng)])
    compact(store)  # a second compaction must not resurrect the old batches
    assert Store(tmp_path).query("SELECT count(*) AS n FROM episodes")[0]["n"] == 4
    assert not list(tmp_path.rglob("*.partial"))

"""fnlp_bench.data.parquet: Parquet round trip, determinism, reading splits, shard layout."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from fnlp_bench.data import (
    dataset_splits, dataset_statistics, iter_records, list_shards, make_fake_records, read_split, sha256_file,
    write_hdf5_cache, write_shard,
)
from fnlp_bench.errors import UserError


def assert_records_equal(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for k in a:
        if k in ("features", "y"):
            assert b[k].dtype == np.asarray(a[k]).dtype, k
            np.testing.assert_array_equal(b[k], a[k])
        else:
            assert a[k] == b[k], k
            assert type(a[k]) is type(b[k]), k


def test_round_trip_exact(dataset):
    d, recs, _ = dataset
    for split in ("train", "test"):
        back = list(iter_records(d, split))
        assert len(back) == len(recs[split])
        for a, b in zip(recs[split], back):
            assert_records_equal(a, b)
    assert [r["nlp_id"] for r in iter_records(d)] == sorted(
        [r["nlp_id"] for r in recs["test"]]) + [r["nlp_id"] for r in recs["train"]]
    assert dataset_splits(d) == ["test", "train"]


def test_round_trip_rewrite_identical(tmp_path):
    recs = make_fake_records(6, "val", seed=3)
    h1 = write_shard(recs, tmp_path / "a", "val-0")
    back = list(iter_records(tmp_path / "a", "val"))
    h2 = write_shard(back, tmp_path / "b", "val-0")
    assert h1 == h2


def test_parquet_deterministic(tmp_path):
    recs = make_fake_records(8, "train", seed=4)
    h1 = write_shard(recs, tmp_path / "a", "s")
    time.sleep(1.1)
    h2 = write_shard(recs, tmp_path / "b", "s")
    assert h1 == h2
    assert sorted(h1) == ["constraints/s.parquet", "mis/s.parquet", "nlps/s.parquet", "variables/s.parquet"]
    for name, digest in h1.items():
        assert sha256_file(tmp_path / "a" / name) == digest == sha256_file(tmp_path / "b" / name)
    assert not [p for p in (tmp_path / "a").rglob("*") if ".tmp" in p.name]


def test_read_split_and_pandas(dataset):
    d, recs, _ = dataset
    tabs = read_split(d, "train")
    assert tabs["nlps"].num_rows == 12
    assert tabs["variables"].num_rows == sum(len(r["y"]) for r in recs["train"])
    with pytest.raises(UserError, match="no NLPs of split 'nope'"):
        read_split(d, "nope")


def test_pandas_reads_tables(dataset):
    d, recs, _ = dataset
    pd = pytest.importorskip("pandas")
    nlps = pd.read_parquet(d / "shards" / "nlps" / "train-00000.parquet")
    assert list(nlps["nlp_id"]) == [r["nlp_id"] for r in recs["train"][:7]]
    var = pd.read_parquet(d / "shards" / "variables" / "train-00001.parquet")
    first = var[var["nlp_id"] == recs["train"][7]["nlp_id"]]
    np.testing.assert_array_equal(np.stack(first["features"].to_numpy()), recs["train"][7]["features"])
    assert list(first["y"]) == list(recs["train"][7]["y"])
    mis = read_split(d, "train")["mis"].to_pandas()
    assert len(mis) == sum(len(r["mis"]) for r in recs["train"])


def test_duckdb_reads_tables(dataset):
    duckdb = pytest.importorskip("duckdb")
    d, recs, _ = dataset
    n = duckdb.sql(f"SELECT count(*) FROM '{d}/shards/nlps/*.parquet' WHERE split = 'train'").fetchall()[0][0]
    assert n == 12


def test_incomplete_shard_invisible(tmp_path):
    recs = make_fake_records(3, "train", seed=7)
    write_shard(recs, tmp_path, "a")
    (tmp_path / "nlps" / ".b.parquet.tmp-1").write_bytes(b"partial")
    assert list_shards(tmp_path) == ["a"]
    assert len(list(iter_records(tmp_path, "train"))) == 3


def test_generator_layout_shards_subdir_and_timings(tmp_path):
    """The generator's layout: shards in DIR/shards/{table}/ with progress/{shard}.done.json timing markers."""
    out = tmp_path / "gen"
    train, test = make_fake_records(4, "train", seed=8), make_fake_records(2, "test", seed=9)
    write_shard(train, out / "shards", "train-00000")
    write_shard(test, out / "shards", "test-00000")
    timings = [{"nlp_id": r["nlp_id"], "build_s": 0.1, "solver_time_s": 1.0 + i, "label_wall_s": 2.0 + i}
               for i, r in enumerate(train)]
    (out / "progress").mkdir()
    (out / "progress" / "train-00000.done.json").write_text(json.dumps({"timings": timings}))
    assert list_shards(out) == ["shards/test-00000", "shards/train-00000"]
    for a, b in zip(train, iter_records(out, "train")):
        assert_records_equal(a, b)
    st = dataset_statistics(out, splits=["train"])
    assert list(st["splits"]) == ["train"] and st["total"]["n_nlps"] == 4
    lab = st["splits"]["train"]["labelling"]
    assert lab["n_timed"] == 4 and lab["median_wall_time_s"] == 3.5 and lab["median_solver_time_s"] == 2.5
    st = dataset_statistics(out)
    assert st["splits"]["test"]["labelling"]["median_wall_time_s"] is None and st["total"]["n_nlps"] == 6
    h = write_hdf5_cache(out / "shards", out / "train.h5", split="train")
    assert h == write_hdf5_cache(train, tmp_path / "train.h5")


def test_flat_layout_of_schema_1_is_refused_with_the_fix(tmp_path):
    recs = make_fake_records(2, "train", seed=5)
    write_shard(recs, tmp_path / "new", "train-00000")
    (tmp_path / "old" / "shards").mkdir(parents=True)
    for t in ("nlps", "variables", "constraints", "mis"):  # the schema-1 names: shards/{shard}.{table}.parquet
        (tmp_path / "new" / t / "train-00000.parquet").rename(tmp_path / "old" / "shards" / f"train-00000.{t}.parquet")
    with pytest.raises(UserError, match=r"flat shards/ layout of dataset schema version 1 .*train-00000\.nlps\.parquet"
                                        r".*regenerate it with this fnlp-bench"):
        list(iter_records(tmp_path / "old", "train"))

"""Shared fixtures of the fnlp_bench.data tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from fnlp_bench.data import (
    dataset_statistics, load_manifest, make_fake_records, write_hdf5_cache, write_manifest, write_shard,
)


@pytest.fixture()
def dataset(tmp_path: Path):
    """Two train shards and one test shard (the generator's layout, ``shards/{table}/``), an HDF5 cache
    per split, and a manifest."""
    d = tmp_path / "ds"
    recs = {"train": make_fake_records(12, "train", seed=1), "test": make_fake_records(5, "test", seed=2)}
    files = {}
    for part, name in ((recs["train"][:7], "train-00000"), (recs["train"][7:], "train-00001"),
                       (recs["test"], "test-00000")):
        files |= {f"shards/{f}": h for f, h in write_shard(part, d / "shards", name).items()}
    for s in recs:
        files |= write_hdf5_cache(d, d / f"{s}.h5", split=s)
    stats = dataset_statistics(d)
    man = write_manifest(d, {"n_train": 12, "n_test": 5}, files, {"train": 12, "test": 5}, stats)
    assert man == load_manifest(d)
    return d, recs, files

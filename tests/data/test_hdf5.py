"""fnlp_bench.data.hdf5: the packed HDF5 training cache, determinism and layout."""

from __future__ import annotations

import json
import time

import numpy as np

from fnlp_bench.data import SCHEMA_VERSION, make_fake_records, sha256_file, write_hdf5_cache, write_shard
from fnlp_bench.nlp import CONSTRAINT_TYPES, VARIABLE_CLASSES


def test_hdf5_deterministic(tmp_path):
    recs = make_fake_records(8, "train", seed=5)
    write_shard(recs, tmp_path, "s")
    h1 = write_hdf5_cache(tmp_path, tmp_path / "x" / "train.h5", split="train")
    time.sleep(1.1)
    h2 = write_hdf5_cache(recs, tmp_path / "y" / "train.h5")
    assert h1 == h2 == {"train.h5": sha256_file(tmp_path / "x" / "train.h5")}


def test_hdf5_layout(dataset):
    import h5py

    d, recs, _ = dataset
    rs = recs["train"]
    with h5py.File(d / "train.h5", "r") as f:
        assert int(f.attrs["schema_version"]) == SCHEMA_VERSION
        off = f["var_offsets"][()]
        assert off.dtype == np.int64 and off.tolist() == [0, *np.cumsum([len(r["y"]) for r in rs]).tolist()]
        np.testing.assert_array_equal(f["features"][()], np.concatenate([r["features"] for r in rs]))
        assert f["y"].dtype == np.int8 and f["var_t"].dtype == np.int16 and f["var_kind_class"].dtype == np.int8
        np.testing.assert_array_equal(f["var_kind_class"][()], [VARIABLE_CLASSES.index(c) for r in rs
                                                                 for c in r["variables"]["cls"]])
        assert [s.decode() for s in f["nlp_ids"][()]] == [r["nlp_id"] for r in rs]
        assert f["nlp_feasible"][()].tolist() == [int(r["feasible"]) for r in rs]
        types = json.loads(f.attrs["edge_types"])
        assert types == [t for t in CONSTRAINT_TYPES if t in ("Equal", "Kin", "PoseDiff", "Collision")]
        for t in types:
            idx, nlp = f["edges"][t]["index"][()], f["edges"][t]["nlp"][()]
            want = [[off[k] + v for v in vs] for k, r in enumerate(rs)
                    for tt, vs in zip(r["constraints"]["type"], r["constraints"]["variables"])
                    if tt == t and len(vs) > 1]
            w = max(len(x) for x in want)
            assert idx.shape == (len(want), w) == (len(want), f["edges"][t].attrs["arity"])
            assert [list(row[row >= 0]) for row in idx] == want
            assert np.all(np.diff(nlp) >= 0)

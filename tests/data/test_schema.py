"""fnlp_bench.data.schema: the Parquet schemas and record validation."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from fnlp_bench.data import SCHEMA_VERSION, SCHEMAS, TABLES, make_fake_records, write_shard


def test_parquet_schema(dataset):
    d, _, _ = dataset
    for t in TABLES:
        schema = pq.read_schema(d / "shards" / t / "train-00000.parquet")
        assert schema.equals(SCHEMAS[t], check_metadata=False)
        assert schema.metadata[b"fnlp_bench.schema_version"] == str(SCHEMA_VERSION).encode()
    meta = pq.read_metadata(d / "shards" / "variables" / "train-00000.parquet")
    assert meta.row_group(0).column(0).compression == "ZSTD"


def test_invalid_record_rejected(tmp_path):
    rec = make_fake_records(1, "train", seed=6)[0]
    bad = dict(rec, y=np.zeros_like(rec["y"]), mis=[], labelling=dict(rec["labelling"], certified=[]))
    with pytest.raises(ValueError, match="train-000000"):
        write_shard([bad], tmp_path, "s")
    with pytest.raises(ValueError, match="unexpected keys"):
        write_shard([dict(rec, extra=1)], tmp_path, "s")
    with pytest.raises(ValueError, match="twice"):
        write_shard([rec, rec], tmp_path, "s")
    assert list(tmp_path.iterdir()) == []

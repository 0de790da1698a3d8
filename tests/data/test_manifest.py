"""fnlp_bench.data.manifest: the manifest and verify()'s one-line errors."""

from __future__ import annotations

import json

import pytest

from fnlp_bench.data import SCHEMA_VERSION, iter_records, load_manifest, sha256_file, verify, write_manifest
from fnlp_bench.errors import UserError


def _one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def test_verify_ok(dataset):
    d, _, files = dataset
    verify(d)
    doc = load_manifest(d)
    assert doc["files"] == files and doc["schema_version"] == SCHEMA_VERSION
    assert doc["counts"] == {"train": 12, "test": 5}
    assert doc["statistics"]["splits"]["train"]["n_nlps"] == 12
    text = (d / "manifest.json").read_text()
    assert text == json.dumps(json.loads(text), sort_keys=True, indent=2) + "\n"


def test_verify_corrupted(dataset):
    d, _, _ = dataset
    p = d / "shards" / "variables" / "train-00001.parquet"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(UserError) as e:
        verify(d)
    msg = _one_line(e)
    assert str(p) in msg and "corrupted (sha256 mismatch)" in msg and "fnlp-bench generate" in msg


def test_verify_missing_file(dataset):
    d, _, _ = dataset
    (d / "test.h5").unlink()
    with pytest.raises(UserError) as e:
        verify(d)
    assert str(d / "test.h5") in _one_line(e) and "missing" in str(e.value)


def test_verify_wrong_schema_version(dataset):
    d, _, _ = dataset
    m = d / "manifest.json"
    doc = json.loads(m.read_text())
    doc["schema_version"] = 0
    m.write_text(json.dumps(doc))
    with pytest.raises(UserError) as e:
        verify(d)
    msg = _one_line(e)
    assert str(m) in msg
    assert (f"schema version 0, this fnlp-bench reads version {SCHEMA_VERSION}; regenerate it with this fnlp-bench "
            "(fnlp-bench generate), or read it with an fnlp-bench that reads schema version 0") in msg
    with pytest.raises(UserError, match="schema version 0"):
        list(iter_records(d, "train"))


def test_verify_missing_manifest(dataset):
    d, _, _ = dataset
    (d / "manifest.json").unlink()
    with pytest.raises(UserError) as e:
        verify(d)
    assert str(d / "manifest.json") in _one_line(e)


def test_verify_unreadable_parquet(dataset):
    d, _, files = dataset
    p = d / "shards" / "mis" / "train-00000.parquet"
    p.write_bytes(b"not a parquet file")
    files = dict(files, **{"shards/mis/train-00000.parquet": sha256_file(p)})
    doc = load_manifest(d)
    write_manifest(d, doc["config"], files, doc["counts"], {})
    with pytest.raises(UserError) as e:
        verify(d)
    msg = _one_line(e)
    assert str(p) in msg and "not a readable Parquet file" in msg

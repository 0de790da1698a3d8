"""Inputs for the report and figure tests: a hand-made stored NLP record (2 keyframes, robot r0 and object b0)
and a real tiny dataset folder of fake records."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

from fnlp_bench.data import (
    SCHEMA_VERSION, dataset_statistics, make_fake_records, write_hdf5_cache, write_manifest, write_shard,
)


def toy_record(actions: list[str], nlp_id: str = "toy") -> dict:
    """``q``, ``A``, ``a`` per keyframe; one Ref, two PoseDiff, a Kin and a Collision; one MIS."""
    names, kinds, ents, ts = [], [], [], []
    for t in range(2):
        for k, e in (("q", "r0"), ("A", "b0"), ("a", "b0")):
            names.append(f"{k}[{e},{t}]"), kinds.append(k), ents.append(e), ts.append(t)
    cons = {"type": ["Ref", "PoseDiff", "Kin", "PoseDiff", "Collision"],
            "variables": [[0], [1, 2], [2, 5, 3], [4, 5, 3], [3, 4]]}
    return {"nlp_id": nlp_id, "actions": list(actions),
            "variables": {"name": names, "kind": kinds, "entity": ents, "t": ts}, "constraints": cons,
            "mis": [[2, 3, 5]]}


def write_fake_dataset(d: Path, counts: Mapping[str, int], preset: str = "fake-v1", seed: int = 3) -> Path:
    """A real dataset folder of fake records (``make_fake_records``) written by the data package's own writers
    (one shard per split under ``shards/``, ``{split}.h5``, a manifest listing every file with its sha256), so it
    passes the readers' integrity check.  ``counts``: NLPs per split.  The fake scenes cannot be rendered."""
    files: dict[str, str] = {}
    for k, (split, n) in enumerate(counts.items()):
        recs = make_fake_records(n, split, seed=seed + k)
        files |= {f"shards/{f}": h for f, h in write_shard(recs, d / "shards", f"{split}-00000").items()}
        files |= write_hdf5_cache(d, d / f"{split}.h5", split=split)
    config = {"preset": {"name": preset}, "seed": seed, "fnlp_bench_version": "0.1.0", "schema_version": SCHEMA_VERSION}
    write_manifest(d, config, files, dict(counts), dataset_statistics(d))
    return d

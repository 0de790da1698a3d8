"""The dataset schema (full description in ``docs/dataset.md``): its version, the four Parquet
table schemas, the keys of a record, :func:`validate_record`, and the checks that a Parquet or
HDF5 file is of this schema version.

A *record* is the plain-Python description of one labelled NLP (see :func:`validate_record`)::

    {"nlp_id": str, "split": str, "index": int, "seed": int, "scene_json": str,
     "actions": [str, ...], "n_keyframes": int,
     "variables": {"name": [...], "kind": [...], "cls": [...], "t": [...], "entity": [...], "dim": [...]},
     "features": float32 array (n_vars, FEATURE_DIM),
     "constraints": {"type": [...], "subtype": [...], "variables": [[int, ...], ...]},
     "feasible": bool, "y": int8 array (n_vars,), "mis": [[int, ...], ...],
     "labelling": {"complete": bool, "budget_hit": bool, "calls_feasible": int,
                   "calls_infeasible": int, "cache_hits": int, "dropped_false_mis": int,
                   "certified": [bool, ...]}}

Labelling *times* are not deterministic and are therefore not part of a record: the generator keeps
them in its ``progress/{shard}.done.json`` markers (``"timings": [{"nlp_id", "label_wall_s",
"solver_time_s", ...}]``), which :func:`fnlp_bench.data.stats.dataset_statistics` reads when present.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from fnlp_bench.errors import UserError
from fnlp_bench.nlp import CONSTRAINT_TYPES, FEATURE_DIM, VARIABLE_CLASSES
from fnlp_bench.data.io import first_line

#: 2: one folder per table under shards/ (#18); 1: one flat shards/ folder
SCHEMA_VERSION = 2
TABLES = ("nlps", "variables", "constraints", "mis")
VARIABLE_KINDS = ("q", "A", "a")

LABELLING_FIELDS: dict[str, pa.DataType] = {
    "complete": pa.bool_(),
    "budget_hit": pa.bool_(),
    "calls_feasible": pa.int64(),
    "calls_infeasible": pa.int64(),
    "cache_hits": pa.int64(),
    "dropped_false_mis": pa.int64(),
}
RECORD_KEYS = frozenset({
    "nlp_id", "split", "index", "seed", "scene_json", "actions", "n_keyframes", "variables",
    "features", "constraints", "feasible", "y", "mis", "labelling",
})
VARIABLE_KEYS = ("name", "kind", "cls", "t", "entity", "dim")
CONSTRAINT_KEYS = ("type", "subtype", "variables")
LABELLING_KEYS = frozenset(LABELLING_FIELDS) | {"certified"}

_INT32 = pa.int32()
_LIST_INT32 = pa.list_(pa.int32())


def _f(name: str, type_: pa.DataType) -> pa.Field:
    return pa.field(name, type_, nullable=False)


def _meta(table: str) -> dict[bytes, bytes]:
    return {
        b"fnlp_bench.schema_version": str(SCHEMA_VERSION).encode(),
        b"fnlp_bench.table": table.encode(),
        b"fnlp_bench.feature_dim": str(FEATURE_DIM).encode(),
        b"fnlp_bench.variable_classes": json.dumps(list(VARIABLE_CLASSES)).encode(),
    }


SCHEMAS: dict[str, pa.Schema] = {
    "nlps": pa.schema(
        [
            _f("nlp_id", pa.string()), _f("split", pa.string()), _f("index", pa.int64()),
            _f("seed", pa.int64()), _f("scene_json", pa.string()), _f("actions", pa.list_(pa.string())),
            _f("n_keyframes", _INT32), _f("n_variables", _INT32), _f("n_constraints", _INT32),
            _f("feasible", pa.bool_()), _f("n_mis", _INT32),
        ]
        + [_f(f"labelling_{k}", t) for k, t in LABELLING_FIELDS.items()],
        metadata=_meta("nlps"),
    ),
    "variables": pa.schema(
        [
            _f("nlp_id", pa.string()), _f("var_index", _INT32), _f("name", pa.string()),
            _f("kind", pa.string()), _f("cls", pa.string()), _f("t", _INT32), _f("entity", pa.string()),
            _f("dim", _INT32), _f("features", pa.list_(pa.float32(), FEATURE_DIM)), _f("y", pa.int8()),
        ],
        metadata=_meta("variables"),
    ),
    "constraints": pa.schema(
        [
            _f("nlp_id", pa.string()), _f("con_index", _INT32), _f("type", pa.string()),
            _f("subtype", pa.string()), _f("variables", _LIST_INT32),
        ],
        metadata=_meta("constraints"),
    ),
    "mis": pa.schema(
        [_f("nlp_id", pa.string()), _f("mis_index", _INT32), _f("variables", _LIST_INT32), _f("certified", pa.bool_())],
        metadata=_meta("mis"),
    ),
}


def validate_record(rec: Mapping) -> None:
    """Raise ``ValueError`` naming the NLP and the field if ``rec`` does not follow the schema.

    Besides types and lengths it checks the label invariant: ``y[i] == 0`` exactly for the variables
    that are in at least one MIS, each MIS is a sorted list of distinct valid variable indices, and
    ``labelling["certified"]`` has one flag per MIS.
    """
    nid = rec.get("nlp_id", "<no nlp_id>")

    def bad(msg: str) -> ValueError:
        return ValueError(f"record {nid!r}: {msg}")

    keys = set(rec)
    if keys != RECORD_KEYS:
        raise bad(f"missing keys {sorted(RECORD_KEYS - keys)}, unexpected keys {sorted(keys - RECORD_KEYS)}")
    for k in ("nlp_id", "split", "scene_json"):
        if not isinstance(rec[k], str):
            raise bad(f"{k} must be a str")
    if not rec["split"]:
        raise bad("split must be non-empty")
    for k in ("index", "seed", "n_keyframes"):
        if isinstance(rec[k], (bool, np.bool_)) or not isinstance(rec[k], (int, np.integer)):
            raise bad(f"{k} must be an int")
    if not -(2**63) <= int(rec["seed"]) < 2**63:
        raise bad("seed must fit in a signed 64-bit integer")
    if not all(isinstance(a, str) for a in rec["actions"]):
        raise bad("actions must be a list of str")
    var = rec["variables"]
    if set(var) != set(VARIABLE_KEYS):
        raise bad(f"variables must have exactly the keys {list(VARIABLE_KEYS)}")
    n = len(var["name"])
    for k in VARIABLE_KEYS:
        if len(var[k]) != n:
            raise bad(f"variables[{k!r}] has {len(var[k])} entries, variables['name'] has {n}")
    bad_kind = set(var["kind"]) - set(VARIABLE_KINDS)
    if bad_kind:
        raise bad(f"unknown variable kinds {sorted(bad_kind)} (known: {list(VARIABLE_KINDS)})")
    bad_cls = set(var["cls"]) - set(VARIABLE_CLASSES)
    if bad_cls:
        raise bad(f"unknown variable classes {sorted(bad_cls)} (known: {list(VARIABLE_CLASSES)})")
    feats = np.asarray(rec["features"])
    if feats.shape != (n, FEATURE_DIM):
        raise bad(f"features has shape {feats.shape}, expected {(n, FEATURE_DIM)}")
    y = np.asarray(rec["y"])
    if y.shape != (n,) or not np.isin(y, (0, 1)).all():
        raise bad(f"y must be {n} values in {{0, 1}}")
    con = rec["constraints"]
    if set(con) != set(CONSTRAINT_KEYS):
        raise bad(f"constraints must have exactly the keys {list(CONSTRAINT_KEYS)}")
    m = len(con["type"])
    for k in CONSTRAINT_KEYS:
        if len(con[k]) != m:
            raise bad(f"constraints[{k!r}] has {len(con[k])} entries, constraints['type'] has {m}")
    bad_type = set(con["type"]) - set(CONSTRAINT_TYPES)
    if bad_type:
        raise bad(f"unknown constraint types {sorted(bad_type)} (known: {list(CONSTRAINT_TYPES)})")
    for j, vs in enumerate(con["variables"]):
        if len(vs) == 0 or min(vs) < 0 or max(vs) >= n:
            raise bad(f"constraint {j} has variable indices {list(vs)} outside [0, {n})")
    lab = rec["labelling"]
    if set(lab) != LABELLING_KEYS:
        raise bad(f"labelling must have exactly the keys {sorted(LABELLING_KEYS)} (timings are not stored; "
                  f"got {sorted(lab)})")
    for k, t in LABELLING_FIELDS.items():
        v = lab[k]
        if t == pa.bool_() and not isinstance(v, (bool, np.bool_)):
            raise bad(f"labelling[{k!r}] must be a bool")
        if t == pa.int64() and (isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer))):
            raise bad(f"labelling[{k!r}] must be an int")
    if len(lab["certified"]) != len(rec["mis"]):
        raise bad(f"labelling['certified'] has {len(lab['certified'])} flags for {len(rec['mis'])} MIS")
    in_mis = np.zeros(n, dtype=bool)
    for k, s in enumerate(rec["mis"]):
        s = [int(i) for i in s]
        if not s or s != sorted(set(s)) or s[0] < 0 or s[-1] >= n:
            raise bad(f"mis[{k}] = {s} must be non-empty, sorted, distinct indices in [0, {n})")
        in_mis[s] = True
    if not np.array_equal(y == 0, in_mis):
        raise bad("y must be 0 exactly for the variables in some MIS and 1 for all others")


def schema_message(what: str, version) -> str:
    """The one-line error for a file of another schema version."""
    return (f"{what} has schema version {version}, this fnlp-bench reads version {SCHEMA_VERSION}; "
            f"regenerate it with this fnlp-bench (fnlp-bench generate), or read it with an fnlp-bench that "
            f"reads schema version {version}")


def check_parquet(path: Path) -> None:
    """``UserError`` if ``path`` is not a readable Parquet file of this schema version."""
    try:
        meta = pq.read_schema(path).metadata or {}
    except Exception as e:  # noqa: BLE001 - any reader failure means an unreadable file
        raise UserError(f"file {path} is not a readable Parquet file ({first_line(e)}); "
                        f"delete it and rerun fnlp-bench generate to rewrite it") from None
    v = meta.get(b"fnlp_bench.schema_version", b"?").decode(errors="replace")
    if v != str(SCHEMA_VERSION):
        raise UserError(schema_message(f"file {path}", v))


def check_hdf5(path: Path) -> None:
    """``UserError`` if ``path`` is not a readable HDF5 file of this schema version."""
    import h5py  # lazy: h5py is slow to import and only needed here for HDF5 files

    try:
        with h5py.File(path, "r") as f:
            v = f.attrs.get("schema_version")
    except Exception as e:  # noqa: BLE001
        raise UserError(f"file {path} is not a readable HDF5 file ({first_line(e)}); "
                        f"delete it and rerun fnlp-bench generate to rewrite it") from None
    if v is None or int(v) != SCHEMA_VERSION:
        raise UserError(schema_message(f"file {path}", None if v is None else int(v)))

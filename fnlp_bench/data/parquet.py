"""Parquet shards: records to Arrow tables and back, :func:`write_shard`, shard listing, reading
splits (:func:`read_split`, :func:`iter_records`).

A shard is four files, one per table: ``nlps/{shard}.parquet``, ``variables/{shard}.parquet``,
``constraints/{shard}.parquet`` and ``mis/{shard}.parquet`` under a shard root (schemas in
:mod:`fnlp_bench.data.schema`, layout in :mod:`fnlp_bench.data.layout`).  The writer is
deterministic: the same records give byte-identical files (for the same pyarrow version, which
the manifest records).  Shard roots are the dataset directory itself and its ``shards/``
subdirectory.  Every reader of a folder with a manifest checks it first
(:func:`fnlp_bench.data.manifest.guard`: sha256, no stray or missing file, counts).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from fnlp_bench.errors import UserError
from fnlp_bench.nlp import FEATURE_DIM
from fnlp_bench.data.io import cleanup, commit, first_line, sha256_file, temp_path
from fnlp_bench.data.layout import SHARD_ROOTS, check_not_flat, shard_files, shard_paths
from fnlp_bench.data.manifest import guard
from fnlp_bench.data.schema import LABELLING_FIELDS, SCHEMAS, TABLES, VARIABLE_KEYS, check_parquet, validate_record

#: Parquet writer settings; pinned so that the same records give byte-identical files
PARQUET_OPTIONS: dict[str, Any] = {
    "compression": "zstd",
    "compression_level": 3,
    "use_dictionary": True,
    "write_statistics": True,
    "version": "2.6",
    "data_page_version": "1.0",
    "row_group_size": 131072,
    "data_page_size": 1 << 20,
}

_INT32 = pa.int32()


def _lengths_to_offsets(lengths: Iterable[int]) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(np.fromiter(lengths, dtype=np.int64))]).astype(np.int32)


def _list_array(lists: list, value_type: pa.DataType, np_dtype) -> pa.ListArray:
    offsets = _lengths_to_offsets(len(x) for x in lists)
    flat = np.fromiter((v for x in lists for v in x), dtype=np_dtype, count=int(offsets[-1]))
    return pa.ListArray.from_arrays(pa.array(offsets, pa.int32()), pa.array(flat, value_type))


def records_to_tables(records: list[Mapping]) -> dict[str, pa.Table]:
    """Validate ``records`` and convert them to the four Arrow tables (schemas :data:`SCHEMAS`)."""
    seen: set[str] = set()
    for r in records:
        validate_record(r)
        if r["nlp_id"] in seen:
            raise ValueError(f"record {r['nlp_id']!r}: nlp_id appears twice")
        seen.add(r["nlp_id"])

    def col(schema: pa.Schema, name: str, values) -> pa.Array:
        return pa.array(values, schema.field(name).type)

    s = SCHEMAS["nlps"]
    nlps = {
        "nlp_id": [r["nlp_id"] for r in records],
        "split": [r["split"] for r in records],
        "index": [int(r["index"]) for r in records],
        "seed": [int(r["seed"]) for r in records],
        "scene_json": [r["scene_json"] for r in records],
        "actions": [list(r["actions"]) for r in records],
        "n_keyframes": [int(r["n_keyframes"]) for r in records],
        "n_variables": [len(r["variables"]["name"]) for r in records],
        "n_constraints": [len(r["constraints"]["type"]) for r in records],
        "feasible": [bool(r["feasible"]) for r in records],
        "n_mis": [len(r["mis"]) for r in records],
    }
    for k, t in LABELLING_FIELDS.items():
        cast = bool if t == pa.bool_() else int
        nlps[f"labelling_{k}"] = [cast(r["labelling"][k]) for r in records]
    t_nlps = pa.Table.from_arrays([col(s, k, nlps[k]) for k in s.names], schema=s)

    s = SCHEMAS["variables"]
    nv = nlps["n_variables"]
    feats = (np.concatenate([np.asarray(r["features"], dtype=np.float32).reshape(-1, FEATURE_DIM) for r in records])
             if records else np.zeros((0, FEATURE_DIM), np.float32))
    var_cols = {
        "nlp_id": [r["nlp_id"] for r, k in zip(records, nv) for _ in range(k)],
        "var_index": np.concatenate([np.arange(k, dtype=np.int32) for k in nv]) if records else [],
    }
    for k in VARIABLE_KEYS:
        var_cols[k] = [x if isinstance(x, str) else int(x) for r in records for x in r["variables"][k]]
    arrays = []
    for k in s.names:
        if k == "features":
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(feats.reshape(-1), pa.float32()), FEATURE_DIM))
        elif k == "y":
            y = np.concatenate([np.asarray(r["y"]).astype(np.int8) for r in records]) if records else []
            arrays.append(pa.array(y, pa.int8()))
        else:
            arrays.append(col(s, k, var_cols[k]))
    t_vars = pa.Table.from_arrays(arrays, schema=s)

    s = SCHEMAS["constraints"]
    nc = nlps["n_constraints"]
    t_cons = pa.Table.from_arrays(
        [
            col(s, "nlp_id", [r["nlp_id"] for r, k in zip(records, nc) for _ in range(k)]),
            pa.array(np.concatenate([np.arange(k, dtype=np.int32) for k in nc]) if records else [], _INT32),
            col(s, "type", [x for r in records for x in r["constraints"]["type"]]),
            col(s, "subtype", [x for r in records for x in r["constraints"]["subtype"]]),
            _list_array([vs for r in records for vs in r["constraints"]["variables"]], pa.int32(), np.int32),
        ],
        schema=s,
    )

    s = SCHEMAS["mis"]
    nm = nlps["n_mis"]
    t_mis = pa.Table.from_arrays(
        [
            col(s, "nlp_id", [r["nlp_id"] for r, k in zip(records, nm) for _ in range(k)]),
            pa.array(np.concatenate([np.arange(k, dtype=np.int32) for k in nm]) if records else [], _INT32),
            _list_array([m for r in records for m in r["mis"]], pa.int32(), np.int32),
            col(s, "certified", [bool(c) for r in records for c in r["labelling"]["certified"]]),
        ],
        schema=s,
    )
    return {"nlps": t_nlps, "variables": t_vars, "constraints": t_cons, "mis": t_mis}


def write_shard(records: list[Mapping], out_dir: Path | str, shard_name: str) -> dict[str, str]:
    """Write ``records`` as one Parquet shard under the shard root ``out_dir`` (``out_dir/{table}/
    {shard_name}.parquet``); return ``{path relative to out_dir: sha256}``.

    Atomic per file; the ``nlps`` file is moved into place last, so its presence means the whole
    shard is there.  Deterministic: the same records give byte-identical files.
    Records are validated first (``ValueError`` naming the NLP and field on a schema violation).
    """
    _check_name(shard_name, "shard name")
    out = Path(out_dir)
    tables = records_to_tables(list(records))
    for t in TABLES:
        (out / t).mkdir(parents=True, exist_ok=True)
    names = shard_files(shard_name)
    order = ("variables", "constraints", "mis", "nlps")
    plan = [(temp_path(out / names[t]), out / names[t], t) for t in order]
    try:
        for tmp, _, t in plan:
            pq.write_table(tables[t], tmp, **PARQUET_OPTIONS)
        digests = {names[t]: sha256_file(tmp) for tmp, _, t in plan}
        commit([(tmp, final) for tmp, final, _ in plan])
    finally:
        cleanup(tmp for tmp, _, _ in plan)
    return dict(sorted(digests.items()))


def _check_name(name: str, what: str) -> None:
    if not name or name.startswith(".") or not re.fullmatch(r"[A-Za-z0-9._+-]+", name):
        raise ValueError(f"{what} {name!r} must be non-empty, not start with '.', and use only [A-Za-z0-9._+-]")


def list_shards(directory: Path | str) -> list[str]:
    """The complete shards (those with an ``nlps`` file) under ``directory`` and ``directory/shards``.

    Returned as shard ids relative to ``directory`` (``"shards/train-00000"``), sorted within each
    shard root, the top folder first (:func:`fnlp_bench.data.layout.shard_paths` gives the files).
    A folder with a manifest is verified against it first (:func:`fnlp_bench.data.manifest.guard`);
    one in the flat layout of schema version 1 is refused.
    """
    d = Path(directory)
    if not d.is_dir():
        raise UserError(f"dataset directory {d} does not exist")
    guard(d)
    check_not_flat(d)
    out = []
    for sub in SHARD_ROOTS:
        folder = (d / sub if sub else d) / "nlps"
        names = sorted(p.name[: -len(".parquet")] for p in folder.glob("*.parquet") if not p.name.startswith("."))
        out.extend(f"{sub}/{n}" if sub else n for n in names)
    return out


def read_table(path: Path, columns: list[str] | None = None) -> pa.Table:
    """The Parquet file ``path`` (only ``columns``), checked for this schema version; ``UserError`` if unreadable."""
    if not path.is_file():
        raise UserError(f"file {path} is missing; rerun fnlp-bench generate to rewrite it")
    check_parquet(path)
    try:
        return pq.read_table(path, columns=columns)
    except Exception as e:  # noqa: BLE001
        raise UserError(f"file {path} is not a readable Parquet file ({first_line(e)}); "
                        f"delete it and rerun fnlp-bench generate to rewrite it") from None


def _split_filter(nlps: pa.Table, split: str) -> np.ndarray:
    return pc.equal(nlps["split"], split).to_numpy(zero_copy_only=False).astype(bool)


def _repeat_mask(mask: np.ndarray, counts: np.ndarray) -> np.ndarray:
    return np.repeat(mask, counts)


def _read_shard_split(d: Path, shard: str, split: str | None) -> dict[str, pa.Table] | None:
    files = shard_paths(d, shard)
    nlps = read_table(files["nlps"])
    if split is None:
        mask = np.ones(nlps.num_rows, dtype=bool)
    else:
        mask = _split_filter(nlps, split)
        if not mask.any():
            return None
    out = {"nlps": nlps.filter(pa.array(mask)) if not mask.all() else nlps}
    for t, count_col in (("variables", "n_variables"), ("constraints", "n_constraints"), ("mis", "n_mis")):
        tab = read_table(files[t])
        counts = nlps[count_col].to_numpy()
        if tab.num_rows != int(counts.sum()):
            raise UserError(f"file {files[t]} has {tab.num_rows} rows, {files['nlps']} says "
                            f"{int(counts.sum())}; delete the shard and rerun fnlp-bench generate")
        if not mask.all():
            tab = tab.filter(pa.array(_repeat_mask(mask, counts)))
        out[t] = tab
    return out


def dataset_splits(directory: Path | str) -> list[str]:
    """The split names present in the dataset, sorted."""
    d = Path(directory)
    names: set[str] = set()
    for shard in list_shards(d):
        names.update(read_table(shard_paths(d, shard)["nlps"], ["split"])["split"].to_pylist())
    return sorted(names)


def read_split(directory: Path | str, split: str) -> dict[str, pa.Table]:
    """The four tables (``nlps``, ``variables``, ``constraints``, ``mis``) of one split, as Arrow tables.

    Shards are concatenated in name order; within a table, rows are grouped by NLP in the order of
    the ``nlps`` table.  ``table.to_pandas()`` gives a DataFrame.
    """
    d = Path(directory)
    parts = [p for s in list_shards(d) if (p := _read_shard_split(d, s, split)) is not None]
    if not parts:
        raise UserError(f"no NLPs of split {split!r} in {d} (splits: {', '.join(dataset_splits(d)) or 'none'})")
    return {t: pa.concat_tables([p[t] for p in parts]) for t in TABLES}


def _split_lists(arr: pa.ChunkedArray | pa.Array) -> list[list]:
    lengths = pc.list_value_length(arr).to_numpy(zero_copy_only=False).astype(np.int64)
    flat = pc.list_flatten(arr).to_pylist()
    ends = np.cumsum(lengths)
    return [flat[e - k: e] for e, k in zip(ends.tolist(), lengths.tolist())]


def _tables_to_records(tabs: dict[str, pa.Table]) -> Iterator[dict]:
    nl = tabs["nlps"].to_pydict()
    vt, ct, mt = tabs["variables"], tabs["constraints"], tabs["mis"]
    var_cols = {k: vt[k].to_pylist() for k in VARIABLE_KEYS}
    feats = pc.list_flatten(vt["features"]).to_numpy().astype(np.float32, copy=False).reshape(-1, FEATURE_DIM)
    y = vt["y"].to_numpy().astype(np.int8, copy=False)
    con_type, con_sub = ct["type"].to_pylist(), ct["subtype"].to_pylist()
    con_vars = _split_lists(ct["variables"])
    mis_vars = _split_lists(mt["variables"])
    certified = mt["certified"].to_pylist()
    iv = ic = im = 0
    for i, nid in enumerate(nl["nlp_id"]):
        nv, nc, nm = nl["n_variables"][i], nl["n_constraints"][i], nl["n_mis"][i]
        yield {
            "nlp_id": nid,
            "split": nl["split"][i],
            "index": nl["index"][i],
            "seed": nl["seed"][i],
            "scene_json": nl["scene_json"][i],
            "actions": nl["actions"][i],
            "n_keyframes": nl["n_keyframes"][i],
            "variables": {k: var_cols[k][iv: iv + nv] for k in VARIABLE_KEYS},
            "features": feats[iv: iv + nv].copy(),
            "constraints": {"type": con_type[ic: ic + nc], "subtype": con_sub[ic: ic + nc],
                            "variables": con_vars[ic: ic + nc]},
            "feasible": nl["feasible"][i],
            "y": y[iv: iv + nv].copy(),
            "mis": mis_vars[im: im + nm],
            "labelling": {**{k: nl[f"labelling_{k}"][i] for k in LABELLING_FIELDS},
                          "certified": certified[im: im + nm]},
        }
        iv, ic, im = iv + nv, ic + nc, im + nm


def iter_records(directory: Path | str, split: str | None = None) -> Iterator[dict]:
    """Yield the records of ``split`` (all splits if ``None``) in storage order, one shard in memory at a time.

    The records have exactly the shape that :func:`write_shard` takes (lists of Python scalars,
    ``features`` float32, ``y`` int8), so ``write_shard(list(iter_records(d)), ...)`` round-trips.
    """
    d = Path(directory)
    for shard in list_shards(d):
        part = _read_shard_split(d, shard, split)
        if part is not None:
            yield from _tables_to_records(part)

"""Scoring outside predictions: the predictions file (Parquet or JSON), checked against a dataset, scored by the
:class:`~fnlp_bench.bench.evaluator.Evaluator`.

A predictions file has one row per variable of every NLP of each scored split, with the columns of
:data:`~fnlp_bench.bench.evaluator.PREDICTIONS_COLUMNS` (``nlp_id``, ``variable``, ``p_feasible``).
Parquet: a table with those columns (more columns are ignored).  JSON: an object
``{"format": "fnlp-bench-predictions/1", "predictions": [{"nlp_id": ..., "variable": ...,
"p_feasible": ...}, ...]}``.  Rows may come in any order.  :func:`load_predictions` checks a file
against a dataset (unknown NLPs or variables, duplicates, NaN or out-of-range probabilities,
missing variables: a one-line :class:`~fnlp_bench.errors.UserError` naming the first offender);
:func:`score_predictions` scores it per split; :func:`write_predictions` and :func:`predict_run`
write a trained run's predictions in the same format (the round trip of ``docs/metrics.md``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping, NamedTuple, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch

from fnlp_bench.bench.evaluator import (
    PREDICTIONS_COLUMNS, PREDICTIONS_FORMAT, VAL_NOTE, Evaluator, dataset_preset, predict, validation_ids,
)
from fnlp_bench.data import (PRESETS, SPLITS, commit, dataset_checksum, dataset_splits, load_manifest, read_split, temp_path,
                             write_text_atomic)
from fnlp_bench.errors import UserError
from fnlp_bench.learn import check_run_data, load_model

__all__ = [
    "PredictionRows", "read_predictions", "load_predictions", "write_predictions", "predict_run",
    "score_predictions", "scored_splits", "default_leaderboard",
]

_SUFFIXES = {".parquet": "parquet", ".pq": "parquet", ".json": "json"}
_HOW = (f"see docs/metrics.md (a Parquet table with columns {', '.join(PREDICTIONS_COLUMNS)}, or JSON "
        f"{{\"format\": \"{PREDICTIONS_FORMAT}\", \"predictions\": [rows]}})")


class PredictionRows(NamedTuple):
    """The rows of a predictions file, in file order."""

    nlp_id: list
    variable: list
    p_feasible: np.ndarray  #: float64


def _kind(path: Path) -> str:
    kind = _SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise UserError(f"{path}: a predictions file ends in .parquet or .json, not {path.suffix or 'nothing'!r}; "
                        f"{_HOW}")
    return kind


def _read_parquet(path: Path) -> PredictionRows:
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as e:
        raise UserError(f"{path} is not a readable Parquet file ({str(e).splitlines()[0]}); {_HOW}") from None
    missing = [c for c in PREDICTIONS_COLUMNS if c not in table.column_names]
    if missing:
        raise UserError(f"{path} has no column {missing[0]!r} (columns: {', '.join(table.column_names)}); {_HOW}")
    is_str = lambda t: pa.types.is_string(t) or pa.types.is_large_string(t)  # noqa: E731
    is_num = lambda t: pa.types.is_floating(t) or pa.types.is_integer(t)  # noqa: E731
    checks = (("nlp_id", is_str, "strings"), ("variable", is_str, "strings"), ("p_feasible", is_num, "floats"))
    for c, ok, what in checks:
        t = table.schema.field(c).type
        if not ok(t):
            raise UserError(f"{path}: column {c!r} has type {t}; write {what}")
        nulls = table[c].null_count
        if nulls:
            first = table[c].is_null().to_pylist().index(True)
            raise UserError(f"{path}: row {first}: {c} is null ({nulls} null(s) in all); every row needs all three")
    p = table["p_feasible"].to_numpy().astype(np.float64)
    return PredictionRows(table["nlp_id"].to_pylist(), table["variable"].to_pylist(), p)


def _read_json(path: Path) -> PredictionRows:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{path} is not valid JSON ({e}); {_HOW}") from None
    if isinstance(doc, list):
        raise UserError(f"{path} is a JSON list; wrap the rows as {{\"format\": \"{PREDICTIONS_FORMAT}\", "
                        f"\"predictions\": [rows]}}")
    if not isinstance(doc, dict) or doc.get("format") != PREDICTIONS_FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise UserError(f"{path}: format is {got!r}, expected {PREDICTIONS_FORMAT!r}; {_HOW}")
    rows = doc.get("predictions")
    if not isinstance(rows, list):
        raise UserError(f"{path}: 'predictions' must be a list of rows {{\"nlp_id\", \"variable\", \"p_feasible\"}}")
    ids, names, ps = [], [], []
    for r, row in enumerate(rows):
        if not isinstance(row, dict):
            raise UserError(f"{path}: row {r} is {type(row).__name__}, not an object with "
                            f"{', '.join(PREDICTIONS_COLUMNS)}")
        for c in PREDICTIONS_COLUMNS:
            if c not in row:
                raise UserError(f"{path}: row {r} has no {c!r}; every row needs {', '.join(PREDICTIONS_COLUMNS)}")
        if not isinstance(row["nlp_id"], str) or not isinstance(row["variable"], str):
            raise UserError(f"{path}: row {r}: nlp_id and variable must be strings (as stored), got "
                            f"{row['nlp_id']!r}, {row['variable']!r}")
        p = row["p_feasible"]
        if isinstance(p, bool) or not isinstance(p, (int, float)):
            raise UserError(f"{path}: row {r}: p_feasible must be a number in [0, 1], got {p!r}")
        ids.append(row["nlp_id"])
        names.append(row["variable"])
        ps.append(float(p))
    return PredictionRows(ids, names, np.asarray(ps, dtype=np.float64))


def read_predictions(path: Path | str) -> PredictionRows:
    """The rows of a predictions file (``.parquet`` / ``.pq`` or ``.json``), types checked; no dataset needed."""
    path = Path(path)
    kind = _kind(path)
    if not path.is_file():
        raise UserError(f"predictions file {path} not found; write one with fnlp-bench predict or {_HOW}")
    return _read_parquet(path) if kind == "parquet" else _read_json(path)


def scored_splits(data_dir: Path | str, splits: Sequence[str] | None = None) -> list[str]:
    """``splits`` checked against the dataset (``val`` allowed), or every split of the dataset."""
    present = dataset_splits(data_dir)
    if splits is None:
        return present
    for s in splits:
        if s not in present and s != "val":
            raise UserError(f"dataset {data_dir} has no split {s!r}; its splits: {', '.join(present)} "
                            f"(and {VAL_NOTE})")
    return list(dict.fromkeys(splits))


def _split_ids(data_dir: Path, split: str, nlp_ids: Mapping[str, list]) -> list[str]:
    return validation_ids(data_dir) if split == "val" else nlp_ids[split]


def load_predictions(path: Path | str, data_dir: Path | str,
                     splits: Sequence[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """``{split: {nlp_id: y_pred}}`` from a predictions file, checked against the dataset.

    ``splits`` (default: every split of the dataset; ``val`` = the validation part of ``train``)
    are the splits scored: every variable of each of their NLPs needs exactly one row.  Rows of
    the dataset's other NLPs are not read; a row of an NLP the dataset does not have, of a
    variable its NLP does not have, a second row of a variable, a probability outside [0, 1]
    (or NaN) and a missing variable each raise a one-line ``UserError`` naming the first one.
    """
    path, d = Path(path), Path(data_dir)
    splits = scored_splits(d, splits)
    rows = read_predictions(path)
    present = dataset_splits(d)
    var_names: dict[str, list[str]] = {}  # nlp_id -> variable names in var_index order
    split_of: dict[str, str] = {}
    nlp_ids: dict[str, list[str]] = {}
    for s in present:
        vt = read_split(d, s)["variables"]
        ids, idx, names = vt["nlp_id"].to_pylist(), vt["var_index"].to_pylist(), vt["name"].to_pylist()
        order: list[str] = []
        per: dict[str, dict[int, str]] = {}
        for nid, k, name in zip(ids, idx, names):
            if nid not in per:
                per[nid] = {}
                order.append(nid)
            per[nid][int(k)] = name
        for nid in order:
            var_names[nid] = [per[nid][k] for k in sorted(per[nid])]
            split_of[nid] = s
        nlp_ids[s] = order
    wanted = {nid for s in splits for nid in _split_ids(d, s, nlp_ids)}
    lookup = {nid: {n: k for k, n in enumerate(var_names[nid])} for nid in wanted}
    values = {nid: np.full(len(var_names[nid]), np.nan) for nid in wanted}
    first_row = {nid: np.full(len(var_names[nid]), -1, dtype=np.int64) for nid in wanted}
    for r, (nid, var, p) in enumerate(zip(rows.nlp_id, rows.variable, rows.p_feasible.tolist())):
        if nid not in split_of:
            raise UserError(f"{path}: row {r}: nlp_id {nid!r} is not an NLP of {d} (splits {', '.join(present)}); "
                            f"write the ids as stored, e.g. {next(iter(split_of), '?')!r}, and predict on this "
                            f"dataset")
        if nid not in wanted:
            continue  # an NLP of a split not scored
        k = lookup[nid].get(var)
        if k is None:
            names = var_names[nid]
            raise UserError(f"{path}: row {r}: NLP {nid} has no variable {var!r} (its {len(names)} variables: "
                            f"{', '.join(names[:4])}, ...); write the names as stored in the variables table")
        if not (0.0 <= p <= 1.0):  # NaN fails too
            raise UserError(f"{path}: row {r}: p_feasible = {p} for variable {var} of NLP {nid} is not a probability "
                            f"in [0, 1]; write P(feasible), e.g. sigmoid(logit), not a logit")
        if first_row[nid][k] >= 0:
            raise UserError(f"{path}: row {r}: a second prediction for variable {var} of NLP {nid} (the first is row "
                            f"{first_row[nid][k]}); give each variable exactly one row")
        first_row[nid][k] = r
        values[nid][k] = p
    out: dict[str, dict[str, np.ndarray]] = {}
    for s in splits:
        ids = _split_ids(d, s, nlp_ids)
        gaps = [(nid, int(k)) for nid in ids for k in np.flatnonzero(first_row[nid] < 0)]
        if gaps:
            nid, k = gaps[0]
            n_nlps = len({g[0] for g in gaps})
            raise UserError(f"{path}: no prediction for variable {var_names[nid][k]} of NLP {nid} (split {s}; "
                            f"{len(gaps)} variable(s) of {n_nlps} NLP(s) missing in all); every variable of "
                            f"every NLP of a scored split needs a row (score fewer splits with --split)")
        out[s] = {nid: values[nid] for nid in ids}
    return out


def write_predictions(predictions: Mapping[str, Mapping[str, np.ndarray]], data_dir: Path | str,
                      path: Path | str) -> Path:
    """Write ``{split: {nlp_id: y_pred}}`` (``y_pred`` in ``var_index`` order) as a predictions file.

    Parquet or JSON by the suffix of ``path``.  Rows go in the dataset's split order, NLP order and
    variable order; an NLP given under two splits (``train`` and ``val``) is written once.
    """
    path, d = Path(path), Path(data_dir)
    kind = _kind(path)
    ids_col: list[str] = []
    var_col: list[str] = []
    p_col: list[float] = []
    done: set[str] = set()
    by_id = {nid: y for split in predictions.values() for nid, y in split.items()}
    known = set(dataset_splits(d))
    for s in [s for s in SPLITS if s in known] + sorted(known - set(SPLITS)):
        vt = read_split(d, s)["variables"]
        names: dict[str, dict[int, str]] = {}
        for nid, k, name in zip(vt["nlp_id"].to_pylist(), vt["var_index"].to_pylist(), vt["name"].to_pylist()):
            if nid in by_id and nid not in done:
                names.setdefault(nid, {})[int(k)] = name
        for nid, vs in names.items():
            y = np.asarray(by_id[nid], dtype=np.float64)
            if y.shape != (len(vs),):
                raise ValueError(f"{nid}: {y.shape[0] if y.ndim == 1 else y.shape} predictions for {len(vs)} variables")
            ids_col += [nid] * len(vs)
            var_col += [vs[k] for k in sorted(vs)]
            p_col += y.tolist()
            done.add(nid)
    unknown = sorted(set(by_id) - done)
    if unknown:
        raise UserError(f"{unknown[0]} is not an NLP of {d}; predict on the dataset the file is written for")
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "parquet":
        table = pa.table({"nlp_id": pa.array(ids_col, pa.string()), "variable": pa.array(var_col, pa.string()),
                          "p_feasible": pa.array(p_col, pa.float64())})
        table = table.replace_schema_metadata({"format": PREDICTIONS_FORMAT})
        tmp = temp_path(path)
        pq.write_table(table, tmp)
        commit([(tmp, path)])
    else:
        lines = [json.dumps({"nlp_id": a, "variable": b, "p_feasible": c}) for a, b, c in zip(ids_col, var_col, p_col)]
        write_text_atomic(path, f'{{"format": "{PREDICTIONS_FORMAT}", "predictions": [\n'
                          + ",\n".join(lines) + "\n]}\n")
    return path


def predict_run(run_dir: Path | str, data_dir: Path | str, splits: Sequence[str] | None = None,
                other_data: bool = False) -> dict[str, dict[str, np.ndarray]]:
    """``{split: {nlp_id: y_pred}}`` of a trained run (:func:`~fnlp_bench.bench.evaluator.predict`), as
    :func:`~fnlp_bench.bench.evaluator.evaluate_run` predicts them; ``val`` is the validation part of ``train``.
    A run trained on other data is refused unless ``other_data`` (:func:`fnlp_bench.learn.check_run_data`)."""
    splits = scored_splits(data_dir, splits)
    check_run_data(run_dir, dataset_checksum(data_dir), other_data=other_data)
    model, config = load_model(run_dir)
    if config.threads:
        torch.set_num_threads(int(config.threads))
    out: dict[str, dict[str, np.ndarray]] = {}
    for s in splits:
        if s == "val":
            full = out.get("train") or predict(model, config, data_dir, "train")
            out[s] = {nid: full[nid] for nid in validation_ids(data_dir)}
        else:
            out[s] = predict(model, config, data_dir, s)
    return out


def score_predictions(data_dir: Path | str, predictions: Path | str, splits: Sequence[str] | None = None,
                      threshold: float = 0.5) -> dict[str, dict]:
    """``{split: Evaluator metrics}`` of a predictions file (default: every split of the dataset).

    The same numbers :func:`~fnlp_bench.bench.evaluator.evaluate_run` gives a run whose
    predictions the file holds (without the GNN-only ``geometry_reliance`` probe, which needs the model).
    """
    d = Path(data_dir)
    preds = load_predictions(predictions, d, splits)
    preset = dataset_preset(d)
    ev = Evaluator(preset if preset in PRESETS else None, threshold=threshold)
    return {s: ev.evaluate_split(d, s, p) for s, p in preds.items()}


def default_leaderboard(data_dir: Path | str) -> Path:
    """``leaderboard/<name>``, where ``reproduce`` keeps the dataset's records: ``<name>`` is the data
    folder's name when it starts with the preset's (``data/quick-v5``, ``data/quick-v5-first32``),
    else the versioned preset name."""
    d = Path(data_dir)
    load_manifest(d)
    preset = dataset_preset(d)
    if preset is None:
        raise UserError(f"{d}'s manifest names no preset; pass --leaderboard DIR")
    name = d.absolute().name
    return Path("leaderboard") / (name if name.startswith(preset) else preset)

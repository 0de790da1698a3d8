"""Leaderboard records: one JSON record per trained run scored on a dataset, and their aggregation.

A record (:func:`leaderboard_record`) holds a run's Table I / II metrics per split, its config
and the dataset's identity (preset, seed, sha256 of the data files); :func:`write_record` keeps
it as ``<leaderboard>/runs/<model>-seed<k>-<dataset sha256[:8]>.json``.  An outside model's record
(``fnlp-bench score``) has no run folder: its name, who made it and the sha256 of the scored
predictions file are given explicitly.

Aggregation (:func:`aggregate`): per (dataset checksum, model, split, metric) the mean and the
sample standard deviation (``ddof=1``) over the runs' seeds; with a single seed ``std`` is None.
Table I rows also carry a 95 % bootstrap interval over the split's NLPs, pooled over the seeds
(:func:`fnlp_bench.bench.evaluator.bootstrap_interval`, from the records' per-NLP counts).
The display names and orders of models and splits (shared by the tables and the figures) live
here too, and which splits a table shows (:func:`table_splits`: the held-out ``test`` split is
the "Train" column; the ``train`` split, the data a model was fitted on, only where a dataset has
no ``test``).
"""

from __future__ import annotations

import datetime as _dt
import json
import re
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from fnlp_bench.bench.evaluator import PER_NLP_COUNTS, bootstrap_interval
from fnlp_bench.data import SPLIT_TITLES as DATA_SPLIT_TITLES, dataset_checksum, load_manifest, sha256_file
from fnlp_bench.errors import UserError

__all__ = [
    "SPLIT_TITLES", "MODEL_TITLES", "TABLE_METRICS", "leaderboard_record", "record_name", "write_record",
    "load_records", "aggregate", "model_order", "split_order", "check_model_name", "table_splits", "split_title",
    "TRAIN_FIT_TITLE", "CI_LEVEL", "CI_RESAMPLES",
]

SPLIT_TITLES: dict[str, str] = {**DATA_SPLIT_TITLES, "val": "Val", "all": "All"}  # + validation part, average
MODEL_TITLES: dict[str, str] = {"gnn": "GNN", "mlp": "MLP", "mlp-seq": "MLP-SEQ", "rule": "Rule"}
TABLE_METRICS: dict[str, tuple[str, str]] = {
    "table1": ("acc_feasible", "acc_infeasible"),
    "table2": ("found_over_total", "minimal_over_found"),
}
#: the per-NLP counts (numerator, denominator) behind each Table I metric
_CI_COUNTS = {"acc_feasible": ("correct_feasible", "n_feasible"),
              "acc_infeasible": ("correct_infeasible", "n_infeasible")}
CI_LEVEL, CI_RESAMPLES = 0.95, 2000  #: Table I's bootstrap interval: level and number of resamples
#: the title of the ``train`` split's column where a dataset has no held-out ``test`` split
TRAIN_FIT_TITLE = "Train (fit data)"
#: split display order: the "Train" column (held-out ``test``, else ``train``) first, then the paper's order
_DISPLAY = ("test", "train", "blocks", "robots", "actions", "val")


def table_splits(splits: Iterable[str]) -> list[str]:
    """The splits a table or figure shows, in display order: ``val`` never, ``train`` only where
    there is no held-out ``test`` split (then ``test`` is the "Train" column)."""
    have = set(splits)
    return [s for s in split_order(have) if s != "val" and not (s == "train" and "test" in have)]


def split_title(split: str, splits: Iterable[str]) -> str:
    """A column title: :data:`SPLIT_TITLES`, but ``train`` beside no ``test`` is :data:`TRAIN_FIT_TITLE`."""
    if split == "train" and "test" not in set(splits):
        return TRAIN_FIT_TITLE
    return SPLIT_TITLES.get(split, split)


def _read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text()) if Path(path).is_file() else {}


def _dataset_name(d: Mapping) -> str:
    """The preset name, and for a ``generate --limit`` prefix its per-split NLP counts."""
    name = str(d.get("preset"))
    part = d.get("partial") or {}
    if part:
        name += " (prefix: " + ", ".join(f"{s} {v['nlps']} of {v['of']}" for s, v in sorted(part.items())) + ")"
    return name


#: what a model name in a record may look like (it becomes part of a file name)
MODEL_NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9._+-]{0,63}"


def check_model_name(name: str) -> str:
    """``name`` if it can name a model in a record file (letters, digits, ``._+-``), else a UserError."""
    if not isinstance(name, str) or not re.fullmatch(MODEL_NAME_PATTERN, name):
        raise UserError(f"model name {name!r} cannot name a leaderboard record; use 1-64 letters, digits, "
                        f"'.', '_', '+' or '-' (starting with a letter or digit), e.g. 'my-gnn'")
    return name


def leaderboard_record(run_dir: Path | str | None, data_dir: Path | str, evaluation: Mapping,
                       model: str | None = None, who: str | None = None, seed: int | None = None,
                       predictions: Path | str | None = None) -> dict:
    """One JSON-ready leaderboard record of a trained run (or an outside model) scored on a dataset.

    ``evaluation`` is :func:`fnlp_bench.bench.evaluator.evaluate_run`'s result ``{split: metrics}``
    (or :func:`fnlp_bench.bench.score.score_predictions`'s).
    Keys: ``model``, ``seed``, ``config`` (the run's ``config.json``), ``dataset`` (``preset``,
    ``seed``, ``version`` = fnlp_bench version of the writer, ``schema_version``, ``sha256`` of
    the data files (:func:`fnlp_bench.data.dataset_checksum`), ``counts``), ``splits``
    (``{split: {"n_nlps", "table1", "table2"}}``, plus ``geometry_reliance`` for the GNN),
    ``params``, ``train_time_s``, ``epochs_run``, ``best_epoch`` (from ``metrics.json``),
    ``run_dir``, ``data_dir``, ``created``; ``who`` and ``predictions`` (``{"file", "sha256"}``)
    when given.

    ``model`` / ``seed`` override the run's ``config.json``; ``run_dir=None`` (an outside model)
    needs ``model``.  With no name given or found, a ``UserError`` says so (nothing is written
    with ``model=None``).  ``who``: who made the model and what it is (free text).
    """
    run_dir, data_dir = (Path(run_dir) if run_dir is not None else None), Path(data_dir)
    config = _read_json(run_dir / "config.json") if run_dir is not None else {}
    metrics = _read_json(run_dir / "metrics.json") if run_dir is not None else {}
    if model is None:
        model = config.get("model", metrics.get("model"))
        if model is None:
            where = f"{run_dir} has no config.json or metrics.json naming the model" if run_dir is not None \
                else "no run folder"
            raise UserError(f"no model name for the leaderboard record: {where}; pass model='NAME' "
                            f"(fnlp-bench score --name NAME)")
    check_model_name(model)
    manifest = load_manifest(data_dir)
    mcfg = manifest.get("config", {})
    preset = mcfg.get("preset", {})
    splits = {}
    for s, ev in evaluation.items():
        splits[s] = {"n_nlps": ev.get("n_nlps"), "table1": dict(ev.get("table1", {})),
                     "table2": dict(ev.get("table2", {}))}
        if "per_nlp" in ev:  # Table I's counts per NLP, for the bootstrap interval
            splits[s]["per_nlp"] = {k: list(v) for k, v in ev["per_nlp"].items()}
        if "geometry_reliance" in ev:
            splits[s]["geometry_reliance"] = dict(ev["geometry_reliance"])
    rec = {
        "model": model,
        "seed": int(seed if seed is not None else config.get("seed", 0)),
        "config": config,
        "dataset": {
            "preset": preset.get("name") if isinstance(preset, Mapping) else preset,
            "seed": mcfg.get("seed"),
            "version": mcfg.get("fnlp_bench_version", manifest.get("writer", {}).get("fnlp_bench")),
            "schema_version": manifest.get("schema_version"),
            "sha256": dataset_checksum(data_dir),
            "counts": manifest.get("counts", {}),
            "partial": manifest.get("partial"),
        },
        "splits": splits,
        "params": metrics.get("params"),
        "train_time_s": metrics.get("train_time_s"),
        "epochs_run": metrics.get("epochs_run"),
        "best_epoch": metrics.get("best_epoch"),
        "run_dir": str(run_dir) if run_dir is not None else None,
        "data_dir": str(data_dir),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    if who is not None:
        rec["who"] = str(who)
    if predictions is not None:
        rec["predictions"] = {"file": str(predictions), "sha256": sha256_file(predictions)}
    return rec


def record_name(record: Mapping) -> str:
    return f"{record['model']}-seed{record['seed']}-{record['dataset']['sha256'][:8]}.json"


def write_record(record: Mapping, leaderboard_dir: Path | str) -> Path:
    """Write ``record`` to ``<leaderboard_dir>/runs/<model>-seed<k>-<sha[:8]>.json`` (overwrites).

    A file that already holds the same record but for its ``created`` time is left as it is, so a
    rerun that changes nothing (``reproduce`` on finished work) leaves the committed records alone."""
    p = Path(leaderboard_dir) / "runs" / record_name(record)
    if p.is_file():
        try:
            old = json.loads(p.read_text())
        except (OSError, ValueError):
            old = None
        if isinstance(old, dict) and {k: v for k, v in old.items() if k != "created"} == \
                json.loads(json.dumps({k: v for k, v in record.items() if k != "created"})):
            return p
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    return p


def load_records(leaderboard_dir: Path | str) -> list[dict]:
    """Every record under ``<leaderboard_dir>/runs/``, sorted by file name."""
    d = Path(leaderboard_dir) / "runs"
    return [json.loads(p.read_text()) for p in sorted(d.glob("*.json"))] if d.is_dir() else []


def model_order(models: Iterable[str]) -> list[str]:
    known = list(MODEL_TITLES)
    return sorted(set(models), key=lambda m: (known.index(m) if m in known else len(known), m))


def split_order(splits: Iterable[str]) -> list[str]:
    known = list(_DISPLAY)
    return sorted(set(splits), key=lambda s: (known.index(s) if s in known else len(known), s))


def _interval(per_nlp: Mapping[int, Mapping | None], seeds: Sequence[int], metric: str) -> list[float] | None:
    """Table I's bootstrap interval of ``metric`` pooled over ``seeds`` (None where a seed's record has no
    per-NLP counts, or the seeds scored different NLPs)."""
    got = [per_nlp.get(k) for k in seeds]
    if not seeds or any(g is None for g in got) or len({tuple(g.get("nlp_id", ())) for g in got}) != 1:
        return None
    num, den = _CI_COUNTS[metric]
    ci = bootstrap_interval([g[num] for g in got], [g[den] for g in got], n_resamples=CI_RESAMPLES, level=CI_LEVEL)
    return None if ci is None else [ci[0], ci[1]]


def aggregate(records: Sequence[Mapping]) -> list[dict]:
    """Rows ``{dataset, dataset_sha256, model, split, table, metric, mean, std, n, seeds, values, ci}``.

    Grouped by (dataset checksum, model, split, metric) over seeds (a repeated seed counts
    once, the last record wins); ``std`` uses ``ddof=1`` and is None for ``n=1``.  Metric
    values that are None (empty denominators) are left out of the mean.  ``ci`` (Table I only,
    else None): the :data:`CI_LEVEL` bootstrap interval ``[low, high]`` over the split's NLPs,
    pooled over the seeds (:func:`~fnlp_bench.bench.evaluator.bootstrap_interval`; None for
    records without per-NLP counts).
    """
    by: dict[tuple, dict[int, float | None]] = {}
    per: dict[tuple, dict[int, Mapping | None]] = {}
    names: dict[str, str] = {}
    for r in records:
        sha = r["dataset"]["sha256"]
        names[sha] = _dataset_name(r["dataset"])
        for split, ev in r.get("splits", {}).items():
            per.setdefault((sha, r["model"], split), {})[int(r["seed"])] = ev.get("per_nlp")
            for table, metrics in TABLE_METRICS.items():
                for m in metrics:
                    by.setdefault((sha, r["model"], split, table, m), {})[int(r["seed"])] = ev.get(table, {}).get(m)
    rows = []
    for (sha, model, split, table, metric), vals in by.items():
        seeds = sorted(k for k, v in vals.items() if v is not None)
        xs = np.array([vals[k] for k in seeds], dtype=float)
        n = len(xs)
        rows.append({
            "dataset": names[sha], "dataset_sha256": sha, "model": model, "split": split, "table": table,
            "metric": metric, "mean": float(xs.mean()) if n else None,
            "std": float(xs.std(ddof=1)) if n > 1 else None, "n": n, "seeds": seeds,
            "values": [float(x) for x in xs],
            "ci": _interval(per[(sha, model, split)], seeds, metric) if metric in _CI_COUNTS else None,
        })
    mo, so = model_order(r["model"] for r in rows), split_order(r["split"] for r in rows)
    tm = {m: i for t in TABLE_METRICS.values() for i, m in enumerate(t)}
    rows.sort(key=lambda r: (r["dataset"], r["dataset_sha256"], r["table"], mo.index(r["model"]),
                             so.index(r["split"]), tm[r["metric"]]))
    return rows

"""Table III of Ortiz-Haro et al. (ICRA 2023): the cost of finding ONE minimal infeasible subgraph.

:func:`run_table3` takes the first ``n_per_split`` infeasible NLPs of each split (stored
``feasible=False`` with at least one stored MIS), rebuilds each NLP from its ``scene_json`` and
``actions``, and runs every method of :data:`METHODS` on it, each with a FRESH
:class:`~fnlp_bench.conflicts.CachedOracle` around a :class:`~fnlp_bench.conflicts.SolverOracle`.

Per NLP and method it records

* ``calls``: solved NLPs = real solver calls (feasible + infeasible), cache and witness hits
  excluded; for the expert methods (Expert, GNN+e) the solves under the relaxed
  (no-collision) oracle are included, as in :func:`fnlp_bench.conflicts.extract`;
* ``wall_time_s``: wall time of the extraction (``compute``), **without** the model's inference
  (reported apart per split as ``inference_time_s``) and without any certification;
* ``conflict`` (variable names), ``size`` and ``is_stored_mis`` (the returned set equals one of
  the NLP's stored MIS; with an incomplete labelling a False does not prove non-minimality);
* ``certified`` (checked after the timed part, with a fresh cache: the conflict is infeasible,
  every one-smaller subgraph has a witness, and it is not ``refuted``) and ``refuted`` (the
  conflict solves from the witness of a one-smaller subgraph: a solver miss, the guard that
  labelling applies).  Per split and method, ``n_certified`` / ``n_refuted`` count them.

Oracle ("Solve + Reduce on a true MIS") starts from the NLP's smallest stored MIS.  Timings are
wall-clock on whatever machine runs it: run it alone (one process per core at most) when the
numbers matter.

Table III = per split and method ``(sum calls / sum calls of GNN+g1, sum time / sum time of
GNN+g1)``; the pseudo-split ``all`` pools every split.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from fnlp_bench.bench.evaluator import predict
from fnlp_bench.bench.paper import PAPER_TABLE3
from fnlp_bench.conflicts import (
    CachedOracle, Expert, NeighbourGuard, SolverOracle, Stats, certify_mis, make_algorithm, refuted_by_neighbour_witness,
)
from fnlp_bench.core import Scene, parse_actions
from fnlp_bench.data import dataset_checksum, dataset_splits, iter_records, load_manifest, sha256_file
from fnlp_bench.learn import check_run_data, load_model
from fnlp_bench.nlp import build_nlp
from fnlp_bench.solve import DEFAULT_RESTARTS, limit_blas_threads

__all__ = ["METHODS", "run_table3", "write_table3", "model_checksum"]

#: Table III row name -> :func:`fnlp_bench.conflicts.make_algorithm` method.
METHODS: dict[str, str] = {
    "GNN+g1": "model+g1",
    "GNN+g1 (paper)": "model+g1-paper",
    "GNN+e": "model+e",
    "Oracle": "oracle",
    "Expert": "expert",
    "General 1": "deletion",
    "General 2": "quickxplain",
}


def _infeasible_records(data_dir: Path, split: str, n: int) -> list[dict]:
    out = []
    for rec in iter_records(data_dir, split):
        if not rec["feasible"] and len(rec["mis"]) > 0:
            out.append(rec)
            if len(out) >= n:
                break
    return out


def _run_one(nlp, method: str, scores: np.ndarray | None, start, seed: int, restarts: int,
             guard: bool = True) -> dict:
    cached = CachedOracle(SolverOracle(nlp, restarts=restarts, seed=seed))
    inner = make_algorithm(method, nlp, cached, scores=scores)
    alg = NeighbourGuard(inner, nlp, seed) if guard else inner
    names = nlp.variable_names
    if method == "oracle":
        conflict = alg.compute(names, start=start)  # type: ignore[call-arg]
    else:
        conflict = alg.compute(names)
    st = alg.stats
    relaxed = 0
    experts = [a for a in (inner, getattr(inner, "reducer", None)) if isinstance(a, Expert)]
    for e in experts:
        relaxed += sum((s for s in e.relaxed_stats.values()), Stats()).calls
    # outside the timed part, with a fresh cache: is the returned set a certified MIS, or a
    # solver miss (it solves from the witness of a one-smaller subgraph, as label_nlp checks)?
    certified = refuted = False
    if conflict is not None:
        check = CachedOracle(SolverOracle(nlp, restarts=restarts, seed=seed))
        certified = certify_mis(check, conflict, require_witness=True)
        refuted = refuted_by_neighbour_witness(nlp, check, frozenset(conflict), seed) is not None
    return {
        "certified": bool(certified and not refuted),
        "refuted": bool(refuted),
        "calls": int(st.calls + relaxed),
        "calls_feasible": int(st.calls_feasible),
        "calls_infeasible": int(st.calls_infeasible),
        "relaxed_calls": int(relaxed),
        "cache_hits": int(st.cache_hits),
        "witness_hits": int(st.witness_hits),
        "wall_time_s": float(st.wall_time_s),
        "repairs": int(alg.repairs) if guard else 0,
        "conflict": None if conflict is None else sorted(conflict, key=nlp._index.__getitem__),
    }


def model_checksum(run_dir: Path | str) -> str:
    """sha256 of a run's ``model.pt``: which trained GNN a Table III was computed with."""
    return sha256_file(Path(run_dir) / "model.pt")


def run_table3(gnn_run_dir: Path | str, data_dir: Path | str, splits: Sequence[str] | None = None,
               n_per_split: int = 100, seed: int = 0, *, methods: Sequence[str] | None = None,
               restarts: int | None = None, progress: bool = False, guard: bool = True,
               other_data: bool = False) -> dict:
    """Table III on ``data_dir`` with the GNN of ``gnn_run_dir`` (see the module docstring).

    A run trained on other data than ``data_dir`` is refused unless ``other_data``
    (:func:`fnlp_bench.learn.check_run_data`).

    ``splits``: default every split of the dataset.  ``seed`` goes to every
    :class:`~fnlp_bench.conflicts.SolverOracle`; ``restarts`` defaults to the dataset preset's (the
    labels' solver setting), else :data:`fnlp_bench.solve.DEFAULT_RESTARTS`.  ``methods``: a
    subset of :data:`METHODS` keys (GNN+g1 is always run: it is the normaliser).

    Returns ``{"table3": {split: {method: [solved_norm, time_norm]}}, "splits": {split: {"n",
    "inference_time_s", "methods": {method: {"calls", "time_s", "n_stored_mis", "n_none",
    "solved_norm", "time_norm"}}}}, "per_nlp": [...], ...}``; a normalised value is None where
    GNN+g1's sum is 0.
    """
    limit_blas_threads()
    data_dir = Path(data_dir)
    t_start = time.perf_counter()
    rows = list(METHODS) if methods is None else ["GNN+g1"] + [m for m in methods if m != "GNN+g1"]
    for m in rows:
        if m not in METHODS:
            raise ValueError(f"unknown Table III method {m!r}; choose from {list(METHODS)}")
    if restarts is None:
        try:
            restarts = int(load_manifest(data_dir)["config"]["preset"].get("restarts", DEFAULT_RESTARTS))
        except Exception:  # noqa: BLE001
            restarts = DEFAULT_RESTARTS
    splits = list(splits) if splits is not None else dataset_splits(data_dir)
    check_run_data(gnn_run_dir, dataset_checksum(data_dir), other_data=other_data)
    model, config = load_model(gnn_run_dir)
    if config.threads:
        torch.set_num_threads(int(config.threads))

    per_nlp: list[dict] = []
    split_out: dict[str, dict] = {}
    for split in splits:
        recs = _infeasible_records(data_dir, split, int(n_per_split))
        t0 = time.perf_counter()
        preds = predict(model, config, data_dir, split) if recs else {}
        inference = time.perf_counter() - t0
        for rec in recs:
            nlp = build_nlp(Scene.from_json(rec["scene_json"]), parse_actions("\n".join(rec["actions"])))
            names = nlp.variable_names
            if names != list(rec["variables"]["name"]):
                raise RuntimeError(f"{rec['nlp_id']}: rebuilt NLP's variables differ from the stored ones")
            scores = np.asarray(preds[rec["nlp_id"]], dtype=float)
            stored = [frozenset(names[i] for i in m) for m in rec["mis"]]
            start = min(stored, key=len)  # Oracle's start: the smallest stored MIS (first on ties)
            for m in rows:
                r = _run_one(nlp, METHODS[m], scores, start, seed, restarts, guard)
                r.update(split=split, nlp_id=rec["nlp_id"], method=m, n_variables=len(names),
                         size=None if r["conflict"] is None else len(r["conflict"]),
                         is_stored_mis=r["conflict"] is not None and frozenset(r["conflict"]) in stored,
                         labelling_complete=bool(rec.get("labelling", {}).get("complete", False)))
                per_nlp.append(r)
                if progress:
                    print(f"[table3] {split} {rec['nlp_id']} {m}: {r['calls']} solves, "
                          f"{r['wall_time_s']:.2f} s, stored MIS: {r['is_stored_mis']}", flush=True)
        split_out[split] = {"n": len(recs), "inference_time_s": inference,
                            "nlp_ids": [r["nlp_id"] for r in recs]}

    def summarise(items: list[dict]) -> dict:
        out = {}
        for m in rows:
            its = [r for r in items if r["method"] == m]
            out[m] = {"calls": int(sum(r["calls"] for r in its)),
                      "time_s": float(sum(r["wall_time_s"] for r in its)),
                      "n_stored_mis": int(sum(r["is_stored_mis"] for r in its)),
                      "n_certified": int(sum(r["certified"] for r in its)),
                      "n_refuted": int(sum(r["refuted"] for r in its)),
                      "n_repairs": int(sum(r.get("repairs", 0) for r in its)),
                      "n_none": int(sum(r["conflict"] is None for r in its))}
        base = out["GNN+g1"]
        for m in rows:
            out[m]["solved_norm"] = out[m]["calls"] / base["calls"] if base["calls"] else None
            out[m]["time_norm"] = out[m]["time_s"] / base["time_s"] if base["time_s"] else None
        return out

    table: dict[str, dict] = {}
    for split in list(splits) + ["all"]:
        items = per_nlp if split == "all" else [r for r in per_nlp if r["split"] == split]
        s = summarise(items)
        if split == "all":
            split_out["all"] = {"n": sum(split_out[x]["n"] for x in splits)}
        split_out[split]["methods"] = s
        table[split] = {m: [s[m]["solved_norm"], s[m]["time_norm"]] for m in rows}
    return {
        "gnn_run_dir": str(gnn_run_dir),
        "gnn_model_sha256": model_checksum(gnn_run_dir),
        "data_dir": str(data_dir),
        "dataset_sha256": dataset_checksum(data_dir),
        "n_per_split": int(n_per_split),
        "seed": int(seed),
        "restarts": int(restarts),
        "guard": bool(guard),
        "methods": rows,
        "table3": table,
        "splits": split_out,
        "per_nlp": per_nlp,
        "paper": {m: {s: list(v) for s, v in d.items()} for m, d in PAPER_TABLE3.items()},
        "wall_time_s": time.perf_counter() - t_start,
    }


def write_table3(result: dict, path: Path | str) -> Path:
    """Save a :func:`run_table3` result as JSON (e.g. ``leaderboard/table3.json``, read by
    :func:`fnlp_bench.bench.tables.build_tables`)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return p

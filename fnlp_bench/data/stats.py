"""Summary statistics of a dataset (:func:`dataset_statistics`), including the conflict kinds
(:func:`mis_kind`: which ``Kin`` constraint a conflict runs through) and, from the generator's
``progress/{shard}.done.json`` markers when present, the labelling times.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from fnlp_bench.data.layout import marker_path, shard_paths
from fnlp_bench.data.parquet import list_shards, read_table
from fnlp_bench.data.schema import LABELLING_FIELDS, SCHEMAS


def _summary(x: np.ndarray) -> dict:
    if x.size == 0:
        return {"mean": None, "min": None, "max": None}
    return {"mean": float(np.mean(x)), "min": int(np.min(x)), "max": int(np.max(x))}


def _hist(x: np.ndarray) -> dict[str, int]:
    vals, counts = np.unique(x.astype(np.int64), return_counts=True)
    return {str(int(v)): int(c) for v, c in zip(vals, counts)}


def _share(mask: np.ndarray) -> float | None:
    return float(np.mean(mask)) if mask.size else None


def _median(x: np.ndarray) -> float | None:
    return float(np.median(x)) if x.size else None


#: what :func:`mis_kind` calls a conflict, by the ``Kin`` constraints inside it (first match wins)
MIS_KINDS = ("handover", "pick", "place", "no-kin")


def mis_kind(mis: set[int], constraints: Iterable[tuple[str, str, Iterable[int]]]) -> str:
    """The kind of a conflict: ``handover`` if a ``Kin/handover`` constraint lies inside it (all of
    its variables in ``mis``), else ``pick``, else ``place`` the same way, else ``no-kin`` (it
    conflicts through `Pos`, `Ref`, `Grasp`, `PoseDiff` and collision rows only).
    ``constraints``: ``(type, subtype, variable indices)`` of the NLP."""
    inside = {sub for t, sub, vs in constraints if t == "Kin" and mis.issuperset(vs)}
    return next((k for k in MIS_KINDS[:3] if k in inside), "no-kin")


def _kind_stats(has_handover: np.ndarray, feasible: np.ndarray, kinds: np.ndarray,
                kind_nlp: np.ndarray) -> dict:
    """Conflict kinds (:func:`mis_kind`) and the infeasible share with and without a handover."""
    inf = ~feasible
    return {
        "mis_kind_histogram": {k: int(np.sum(kinds == k)) for k in MIS_KINDS},
        "infeasible_nlps_with_handover_mis": int(np.sum(inf & kind_nlp)),
        "nlps_with_handover": int(np.sum(has_handover)),
        "infeasible_share_with_handover": _share(inf[has_handover]),
        "infeasible_share_without_handover": _share(inf[~has_handover]),
    }


def _stats(nl: dict[str, np.ndarray], mis_size: np.ndarray, certified: np.ndarray, wall: np.ndarray,
           solver: np.ndarray, kinds: np.ndarray | None = None) -> dict:
    feasible = nl["feasible"]
    calls = nl["labelling_calls_feasible"] + nl["labelling_calls_infeasible"]
    extra = {} if kinds is None else {"conflicts": _kind_stats(nl["has_handover"], feasible, kinds,
                                                                 nl["handover_mis"])}
    return {
        "n_nlps": int(feasible.size),
        "n_feasible": int(feasible.sum()),
        "n_infeasible": int((~feasible).sum()),
        "infeasible_share": _share(~feasible),
        "variables_per_nlp": _summary(nl["n_variables"]),
        "constraints_per_nlp": _summary(nl["n_constraints"]),
        "mis_per_nlp_histogram": _hist(nl["n_mis"]),
        "mis_size_histogram": _hist(mis_size),
        "n_mis": int(mis_size.size),
        "labelling": {
            "median_calls": _median(calls),
            "median_calls_feasible": _median(nl["labelling_calls_feasible"]),
            "median_calls_infeasible": _median(nl["labelling_calls_infeasible"]),
            "certified_share": _share(certified),
            "budget_hit_share": _share(nl["labelling_budget_hit"]),
            "complete_share": _share(nl["labelling_complete"]),
            "dropped_false_mis": int(nl["labelling_dropped_false_mis"].sum()),
            "n_timed": int(np.isfinite(wall).sum()),
            "median_wall_time_s": _median(wall[np.isfinite(wall)]),
            "median_solver_time_s": _median(solver[np.isfinite(solver)]),
            "total_wall_time_s": float(wall[np.isfinite(wall)].sum()),
        },
    } | extra


def _shard_timings(marker: Path) -> dict[str, tuple[float, float]]:
    """``{nlp_id: (label wall s, solver s)}`` from a generator's ``progress/{shard}.done.json``; ``{}`` if absent."""
    try:
        info = json.loads(marker.read_text())
        out = {}
        for t in info.get("timings", []):
            out[str(t["nlp_id"])] = (float(t.get("label_wall_s", np.nan)), float(t.get("solver_time_s", np.nan)))
        return out
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def dataset_statistics(directory: Path | str, splits: Iterable[str] | None = None) -> dict:
    """Summary statistics of the Parquet shards in ``directory``, per split and in total.

    ``splits`` restricts them to those splits (default: all).  Returns
    ``{"splits": {split: S}, "total": S}`` where ``S`` has ``n_nlps``, ``n_feasible``,
    ``n_infeasible``, ``infeasible_share``, ``variables_per_nlp`` / ``constraints_per_nlp``
    (``mean``, ``min``, ``max``), ``mis_per_nlp_histogram`` (MIS count -> NLPs, feasible NLPs
    count as 0), ``mis_size_histogram`` (size -> MIS), ``n_mis`` and ``labelling``:
    ``median_calls`` (feasible + infeasible solver calls per NLP), ``median_calls_feasible``,
    ``median_calls_infeasible``, ``certified_share`` (of MIS), ``budget_hit_share``,
    ``complete_share``, ``dropped_false_mis`` (sum), and, from the ``progress/{shard}.done.json`` markers
    when present, ``n_timed`` (NLPs with a timing), ``median_wall_time_s``,
    ``median_solver_time_s``, ``total_wall_time_s``.  ``conflicts``: ``mis_kind_histogram``
    (:func:`mis_kind` -> MIS), ``infeasible_nlps_with_handover_mis``, ``nlps_with_handover`` (a
    ``handover`` in the action sequence), ``infeasible_share_with_handover`` and
    ``infeasible_share_without_handover``.  Shares and medians are ``None`` when
    undefined.  Histogram keys are strings (JSON).
    """
    d = Path(directory)
    keep = None if splits is None else set(splits)
    cols = ["nlp_id", "split", "n_variables", "n_constraints", "feasible", "n_mis"] + [
        f"labelling_{k}" for k in LABELLING_FIELDS]
    nl_parts, size_parts, cert_parts, mis_split, wall_parts, solver_parts = [], [], [], [], [], []
    kind_parts, hand_parts, hmis_parts = [], [], []
    for shard in list_shards(d):
        files = shard_paths(d, shard)
        nl = read_table(files["nlps"], cols + ["actions"])
        mt = read_table(files["mis"], ["nlp_id", "variables", "certified"])
        split_np = np.asarray(nl["split"].to_pylist(), dtype=object)
        mis_split_np = np.repeat(split_np, nl["n_mis"].to_numpy())
        keep_nlp = np.ones(len(split_np), bool) if keep is None else np.isin(split_np, list(keep))
        keep_mis = np.ones(len(mis_split_np), bool) if keep is None else np.isin(mis_split_np, list(keep))
        if not keep_nlp.any():
            continue
        kinds, hmis = _shard_mis_kinds(files["constraints"], nl["nlp_id"].to_pylist(), mt)
        acts = nl["actions"].to_pylist()
        nl = nl.drop_columns(["actions"])
        hand_parts.append(np.array([any(a.startswith("handover") for a in x) for x in acts], bool)[keep_nlp])
        hmis_parts.append(hmis[keep_nlp])
        kind_parts.append(kinds[keep_mis])
        nl = nl.filter(pa.array(keep_nlp))
        nl_parts.append(nl)
        size_parts.append(pc.list_value_length(mt["variables"]).to_numpy(zero_copy_only=False)[keep_mis])
        cert_parts.append(mt["certified"].to_numpy(zero_copy_only=False)[keep_mis])
        mis_split.append(mis_split_np[keep_mis])
        tim = _shard_timings(marker_path(d, shard))
        pairs = [tim.get(i, (np.nan, np.nan)) for i in nl["nlp_id"].to_pylist()]
        wall_parts.append(np.array([p[0] for p in pairs], dtype=float))
        solver_parts.append(np.array([p[1] for p in pairs], dtype=float))
    if not nl_parts:
        table = SCHEMAS["nlps"].empty_table().select(cols)
    else:
        table = pa.concat_tables(nl_parts)
    nl = {c: table[c].to_numpy(zero_copy_only=False) for c in cols if c != "nlp_id"}
    for c in ("feasible", "labelling_budget_hit", "labelling_complete"):
        nl[c] = nl[c].astype(bool)
    split_col = nl["split"].astype(object)
    cat = lambda parts, dt: np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)  # noqa: E731
    sizes, cert, ms = cat(size_parts, np.int64), cat(cert_parts, bool), cat(mis_split, object)
    wall, solver = cat(wall_parts, float), cat(solver_parts, float)
    kinds = cat(kind_parts, object)
    nl["has_handover"], nl["handover_mis"] = cat(hand_parts, bool), cat(hmis_parts, bool)
    out = {"splits": {}, "total": _stats(nl, sizes, cert, wall, solver, kinds)}
    for s in sorted(set(split_col.tolist())):
        m = split_col == s
        mm = ms == s
        out["splits"][s] = _stats({c: v[m] for c, v in nl.items()}, sizes[mm], cert[mm], wall[m], solver[m],
                                  kinds[mm])
    return out


def _shard_mis_kinds(constraints: Path, nlp_ids: list[str], mis: pa.Table) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`mis_kind` of every MIS of a shard, in file order; per NLP whether one is ``handover``).
    ``mis``: the shard's MIS table (``nlp_id``, ``variables``)."""
    con = read_table(constraints, ["nlp_id", "type", "subtype", "variables"])
    con = con.filter(pc.equal(con["type"], "Kin"))  # only Kin rows decide the kind
    by_nlp: dict[str, list] = {}
    for i, sub, vs in zip(con["nlp_id"].to_pylist(), con["subtype"].to_pylist(), con["variables"].to_pylist()):
        by_nlp.setdefault(i, []).append(("Kin", sub, vs))
    mis_ids = mis["nlp_id"].to_pylist()
    kinds = np.array([mis_kind(set(vs), by_nlp.get(i, ())) for i, vs in zip(mis_ids, mis["variables"].to_pylist())],
                     dtype=object)
    with_h = {i for i, k in zip(mis_ids, kinds) if k == "handover"}
    return kinds, np.array([i in with_h for i in nlp_ids], bool)

"""Fixed metric definitions for Table I (variable accuracy) and Table II (CCA conflicts); see ``docs/metrics.md``.

:class:`Evaluator` scores predictions ``y_pred`` = per-variable probability that the variable is
**feasible** (in no minimal infeasible subgraph, label ``y = 1``); ``Evaluator("quick")`` is tied
to a dataset preset (OGB style: ``expected_input_format``, ``expected_output_format``) and refuses
data of another preset.  :func:`predict` gives those probabilities for a trained run,
:func:`evaluate_run` scores a run on dataset splits.  The predictions *file* format (read and
written by :mod:`~fnlp_bench.bench.score`) is named here, :data:`PREDICTIONS_FORMAT`.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
import torch

from fnlp_bench.data import dataset_checksum, dataset_preset, dataset_splits, get_preset, read_split, write_text_atomic
from fnlp_bench.errors import UserError
from fnlp_bench.learn import (
    FNLPDataset, check_run_data, forward, load_model, load_source, split_train_val, to_device,
)
from fnlp_bench.nlp import VARIABLE_CLASSES

__all__ = [
    "Evaluator", "predict", "evaluate_run", "predicted_components", "geometry_reliance", "PREDICTIONS_FORMAT",
    "PREDICTIONS_COLUMNS", "dataset_preset", "validation_ids", "bootstrap_interval", "PER_NLP_COUNTS",
]

#: the Table I counts kept per NLP (``per_nlp`` of a split's metrics), for :func:`bootstrap_interval`
PER_NLP_COUNTS = ("n_feasible", "correct_feasible", "n_infeasible", "correct_infeasible")

#: the ``format`` tag of a predictions JSON file (and the Parquet file's schema metadata)
PREDICTIONS_FORMAT = "fnlp-bench-predictions/1"
#: the columns of a predictions file (one row per variable of every NLP of each scored split)
PREDICTIONS_COLUMNS: dict[str, str] = {
    "nlp_id": "string, the NLP's id as stored in the dataset (nlps table)",
    "variable": "string, the variable's name as stored (variables table 'name', e.g. 'q[r0,1]')",
    "p_feasible": "float in [0, 1], the predicted probability that the variable is FEASIBLE (label y=1: in "
                  "no minimal infeasible subgraph); predicted infeasible iff p_feasible < threshold (0.5)",
}
#: what the pseudo-split ``val`` is (error messages and docs)
VAL_NOTE = "'val', the validation part of 'train' (its last NLPs by index, no cache of its own)"


def validation_ids(data_dir: Path | str) -> list[str]:
    """The nlp_ids of the validation part of ``train`` (the last ``n_val`` by index, as training
    holds them out: :func:`fnlp_bench.learn.split_train_val`), in index order."""
    nl = read_split(data_dir, "train")["nlps"]

    class _Indexed:  # the two things split_train_val reads of a source
        indices = nl["index"].to_pylist()

        def __len__(self) -> int:
            return len(self.indices)

    ids = nl["nlp_id"].to_pylist()
    _, va = split_train_val(_Indexed(), data_dir)
    return [ids[i] for i in va]


def _find(parent: list[int], a: int) -> int:
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


def predicted_components(y_pred: np.ndarray, edges: Mapping[str, np.ndarray] | Iterable[Sequence[int]],
                         threshold: float = 0.5) -> list[frozenset[int]]:
    """Connected components of the variable-induced subgraph ``G[{i : y_pred[i] < threshold}]``.

    ``edges``: ``{type: (n_cons, arity)}`` local variable indices, ``-1`` padded (HDF5 layout), or
    an iterable of variable-index lists.  A constraint joins its variables only if *all* of them
    are candidates (variable-induced subgraph).  Candidates without such a constraint are
    singleton components.  Components are sorted by their smallest variable.
    """
    y_pred = np.asarray(y_pred, dtype=float)
    cand = np.flatnonzero(y_pred < threshold)
    is_cand = np.zeros(len(y_pred), bool)
    is_cand[cand] = True
    parent = list(range(len(y_pred)))
    rows: Iterable = (r for e in edges.values() for r in np.asarray(e).tolist()) if isinstance(edges, Mapping) else edges
    for row in rows:
        vs = [int(v) for v in row if int(v) >= 0]
        if vs and max(vs) >= len(y_pred):
            raise ValueError(f"constraint on variable {max(vs)}, but y_pred has only {len(y_pred)} entries (index out of range)")
        if not vs or not all(is_cand[v] for v in vs):
            continue
        r0 = _find(parent, vs[0])
        for v in vs[1:]:
            rv = _find(parent, v)
            if rv != r0:
                parent[rv] = r0
    groups: dict[int, set[int]] = {}
    for v in cand.tolist():
        groups.setdefault(_find(parent, v), set()).add(v)
    return sorted((frozenset(g) for g in groups.values()), key=min)


class Evaluator:
    """Table I and Table II metrics of per-variable feasibility predictions (definitions: ``docs/metrics.md``).

    ``Evaluator(dataset=None, threshold=0.5)``: ``dataset`` is a preset name or alias
    (``"quick"``, ``"quick-v5"``; :func:`fnlp_bench.data.get_preset`).  A tied evaluator knows
    its splits (:attr:`splits`: ``{split: n_nlps}``) and says so in :attr:`expected_input_format`;
    :meth:`evaluate_split` then refuses a dataset folder whose manifest names another preset.
    :attr:`expected_output_format` describes the metrics dict.

    ``y_pred[i]`` is the predicted **probability that variable i is feasible**, i.e. in no minimal
    infeasible subgraph (label ``y_i = 1``); ``1 - y_pred[i]`` is the probability that it belongs to
    some MIS.  A variable is *predicted infeasible* iff ``y_pred[i] < threshold`` (0.5), so a
    prediction of exactly 0.5 counts as feasible.

    * Table I: ``acc_feasible`` = share of variables with ``y = 1`` predicted feasible,
      ``acc_infeasible`` = share of variables with ``y = 0`` predicted infeasible, pooled over all
      variables of all NLPs (micro averages).
    * Table II (CCA at ``threshold``): predicted components = connected components of
      ``G[{i : y_pred[i] < threshold}]`` through the non-unary constraints; a true MIS ``M`` is
      *found* if some predicted component ``C ⊇ M``; ``found_over_total`` = found MIS / all true
      MIS; a predicted component is *found* if it contains at least one true MIS and *minimal* if
      it equals a true MIS exactly; ``minimal_over_found`` = minimal components / found components;
      ``no_mis_share`` = components containing no true MIS / all components (a proxy for
      "predicted subgraphs that are feasible": exact where the NLP's MIS enumeration was complete,
      an upper bound otherwise — exact feasibility needs solves).
    """

    expected_input_format = (
        "per NLP: y_pred = float array (n_variables,) in [0, 1], in the NLP's variable order "
        "(var_index), the predicted probability that the variable is FEASIBLE (label y=1, in no "
        "minimal infeasible subgraph); a variable is predicted infeasible iff y_pred < threshold "
        "(default 0.5). evaluate_split takes {nlp_id: y_pred}; evaluate takes an iterable of dicts "
        "{'y': int array (n,), 'y_pred': float array (n,), 'edges': {type: (n_cons, arity) int, -1 "
        "padded} or list of variable-index lists, 'mis': list of variable-index lists, optional "
        "'complete': bool (MIS enumeration complete)}"
    )

    def __init__(self, dataset: str | None = None, threshold: float = 0.5) -> None:
        if dataset is not None and not isinstance(dataset, str):
            raise UserError(f"Evaluator's first argument is the dataset preset (e.g. 'quick'), not {dataset!r}; "
                            f"pass a threshold by keyword: Evaluator(threshold={dataset!r})")
        self.threshold = float(threshold)
        self.preset = get_preset(dataset) if dataset is not None else None
        #: the versioned preset name this evaluator scores (None: any dataset)
        self.dataset: str | None = self.preset.name if self.preset else None
        #: ``{split: number of NLPs}`` of the preset (empty when not tied to one)
        self.splits: dict[str, int] = {k: v.n for k, v in self.preset.splits.items()} if self.preset else {}
        if self.preset:
            parts = ", ".join(f"{k} ({n} NLPs)" for k, n in self.splits.items())
            self.expected_input_format = (
                f"dataset {self.dataset} (splits {parts}; {VAL_NOTE}, {self.preset.n_val()} NLPs). "
                + type(self).expected_input_format + ". A predictions file (fnlp-bench score): Parquet or JSON, "
                "one row per variable of every NLP of each scored split, columns "
                + "; ".join(f"{k}: {v}" for k, v in PREDICTIONS_COLUMNS.items())
                + f"; JSON: {{'format': '{PREDICTIONS_FORMAT}', 'predictions': [{{'nlp_id': ..., 'variable': ..., "
                "'p_feasible': ...}, ...]}")

    @property
    def expected_output_format(self) -> str:
        """The metrics dict :meth:`evaluate` returns (:meth:`evaluate_split` adds ``split``)."""
        m = self._metrics({}, 0)
        return ("dict with n_nlps (int), n_variables (int), threshold (float), "
                f"table1 {{{', '.join(m['table1'])}}}, table2 {{{', '.join(m['table2'])}}}; the ratios "
                "(acc_*, found_over_total, minimal_over_found, no_mis_share*) are floats in [0, 1] or None where "
                "their denominator is 0, the n_* / correct_* entries are the integer counts behind them; "
                "per_nlp {" + ", ".join(PER_NLP_COUNTS) + "}: int lists, one entry per NLP (evaluate_split "
                "adds nlp_id, the NLPs' ids in that order); "
                "evaluate_split adds split (str), evaluate_run gives {split: this dict}")

    def check_dataset(self, data_dir: Path | str) -> None:
        """``UserError`` if this evaluator is tied to a preset and ``data_dir`` holds another one."""
        if self.dataset is None:
            return
        found = dataset_preset(data_dir)
        if found != self.dataset:
            raise UserError(f"{data_dir} holds dataset {found!r}, this Evaluator scores {self.dataset!r}; "
                            f"use Evaluator({found!r}) or a {self.dataset} data folder")

    def nlp_counts(self, y: np.ndarray, y_pred: np.ndarray, edges, mis: Sequence[Sequence[int]],
                   complete: bool = True) -> dict:
        """Raw counts of one NLP (summed by :meth:`evaluate`)."""
        y = np.asarray(y).astype(int)
        y_pred = np.asarray(y_pred, dtype=float)
        if y.shape != y_pred.shape or y.ndim != 1:
            raise ValueError(f"y_pred has shape {y_pred.shape}, labels have shape {y.shape}; "
                             f"expected {self.expected_input_format}")
        if y_pred.size and (not np.all(np.isfinite(y_pred)) or y_pred.min() < 0 or y_pred.max() > 1):
            raise ValueError("y_pred must be probabilities in [0, 1] (of being FEASIBLE), not logits")
        pred_feas = y_pred >= self.threshold
        comps = predicted_components(y_pred, edges, self.threshold)
        true = [frozenset(int(v) for v in m) for m in mis]
        found_mis = sum(1 for m in true if any(m <= c for c in comps))
        with_mis = [c for c in comps if any(m <= c for m in true)]
        minimal = sum(1 for c in comps if c in set(true))
        n_none = len(comps) - len(with_mis)
        return {
            "n_variables": int(y.size),
            "n_feasible": int((y == 1).sum()), "correct_feasible": int(((y == 1) & pred_feas).sum()),
            "n_infeasible": int((y == 0).sum()), "correct_infeasible": int(((y == 0) & ~pred_feas).sum()),
            "n_true_mis": len(true), "n_found_mis": int(found_mis),
            "n_components": len(comps), "n_found_components": len(with_mis), "n_minimal_components": int(minimal),
            "n_components_no_mis": int(n_none), "n_components_no_mis_complete": int(n_none) if complete else 0,
            "n_components_complete": len(comps) if complete else 0,
        }

    def evaluate(self, items: Iterable[Mapping]) -> dict:
        """Metrics over NLPs given as dicts (see :attr:`expected_input_format`); ``per_nlp`` holds
        the Table I counts of each NLP in item order (:data:`PER_NLP_COUNTS`, for the bootstrap)."""
        tot: dict[str, int] = {}
        per: dict[str, list[int]] = {k: [] for k in PER_NLP_COUNTS}
        n = 0
        for it in items:
            c = self.nlp_counts(it["y"], it["y_pred"], it["edges"], it.get("mis", []), bool(it.get("complete", True)))
            for k, v in c.items():
                tot[k] = tot.get(k, 0) + v
            for k in PER_NLP_COUNTS:
                per[k].append(c[k])
            n += 1
        out = self._metrics(tot, n)
        out["per_nlp"] = per
        return out

    def _metrics(self, tot: Mapping[str, int], n: int) -> dict:
        g = lambda k: tot.get(k, 0)  # noqa: E731
        r = lambda a, b: (g(a) / g(b)) if g(b) else None  # noqa: E731
        return {
            "n_nlps": n, "n_variables": g("n_variables"), "threshold": self.threshold,
            "table1": {"acc_feasible": r("correct_feasible", "n_feasible"),
                       "acc_infeasible": r("correct_infeasible", "n_infeasible"),
                       **{k: g(k) for k in ("n_feasible", "correct_feasible", "n_infeasible", "correct_infeasible")}},
            "table2": {"found_over_total": r("n_found_mis", "n_true_mis"),
                       "minimal_over_found": r("n_minimal_components", "n_found_components"),
                       "no_mis_share": r("n_components_no_mis", "n_components"),
                       "no_mis_share_complete_labelling": r("n_components_no_mis_complete", "n_components_complete"),
                       **{k: g(k) for k in ("n_true_mis", "n_found_mis", "n_components", "n_found_components",
                                            "n_minimal_components", "n_components_no_mis",
                                            "n_components_complete", "n_components_no_mis_complete")}},
        }

    def evaluate_split(self, data_dir: Path | str, split: str, predictions: Mapping[str, np.ndarray],
                       nlp_ids: Iterable[str] | None = None) -> dict:
        """Score ``{nlp_id: y_pred}`` on one split: labels and edges from ``{split}.h5``, MIS from the Parquet shards.

        Every NLP of the split (or of ``nlp_ids``, a subset to score) must have a prediction.  The
        pseudo-split ``val`` scores the validation part of ``train`` (:func:`validation_ids`).
        """
        d = Path(data_dir)
        self.check_dataset(d)
        name, split = split, ("train" if split == "val" else split)
        present = dataset_splits(d)
        if split not in present:
            raise UserError(f"dataset {d} has no split {name!r}; its splits: {', '.join(present) or 'none'} "
                            f"(and {VAL_NOTE})")
        if name == "val" and nlp_ids is None:
            nlp_ids = validation_ids(d)
        ds = FNLPDataset(d / f"{split}.h5", in_memory=True)
        tabs = read_split(d, split)
        mis: dict[str, list[list[int]]] = {}
        for nid, vs in zip(tabs["mis"]["nlp_id"].to_pylist(), tabs["mis"]["variables"].to_pylist()):
            mis.setdefault(nid, []).append(vs)
        complete = dict(zip(tabs["nlps"]["nlp_id"].to_pylist(), tabs["nlps"]["labelling_complete"].to_pylist()))
        keep = set(ds.nlp_ids) if nlp_ids is None else set(nlp_ids)
        missing = [i for i in ds.nlp_ids if i in keep and i not in predictions]
        if missing:
            raise UserError(f"no prediction for {len(missing)} NLP(s) of split {name}, e.g. {missing[0]}; "
                            f"give one for every NLP scored")

        scored = [nid for nid in ds.nlp_ids if nid in keep]

        def items():
            for k in range(len(ds)):
                if ds.nlp_ids[k] not in keep:
                    continue
                gr = ds[k]
                yield {"y": gr.y.numpy(), "y_pred": np.asarray(predictions[gr.nlp_id]),
                       "edges": {t: e.numpy() for t, e in gr.edges.items()}, "mis": mis.get(gr.nlp_id, []),
                       "complete": bool(complete.get(gr.nlp_id, True))}

        out = self.evaluate(items())
        ds.close()
        out["per_nlp"]["nlp_id"] = scored
        out["split"] = name
        return out


def bootstrap_interval(correct, total, n_resamples: int = 2000, level: float = 0.95,
                       seed: int = 0) -> tuple[float, float] | None:
    """Percentile bootstrap interval of a pooled accuracy ``Σ correct / Σ total``, resampling NLPs.

    ``correct``, ``total``: per-NLP counts, shape ``(n_nlps,)`` (one run) or ``(n_seeds, n_nlps)``
    (runs of several seeds on the same NLPs, in the same order).  Each of ``n_resamples`` resamples
    draws ``n_nlps`` NLPs with replacement (one draw shared by all seeds), recomputes each seed's
    accuracy and averages the seeds'; the interval is the ``(1 - level) / 2`` and ``(1 + level) / 2``
    percentiles of those averages.  Resamples whose NLPs hold no variable of the class are left
    out.  ``numpy.random.default_rng(seed)`` draws the resamples, so the interval is reproducible.
    None when there are no NLPs or no variable of the class.
    """
    c = np.atleast_2d(np.asarray(correct, dtype=float))
    t = np.atleast_2d(np.asarray(total, dtype=float))
    if c.shape != t.shape:
        raise ValueError(f"correct {c.shape} and total {t.shape} differ in shape")
    n = c.shape[1]
    if n == 0 or not t.sum():
        return None
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_resamples, n))
    mult = np.bincount((idx + n * np.arange(n_resamples)[:, None]).ravel(),
                       minlength=n_resamples * n).reshape(n_resamples, n).astype(float)
    num, den = mult @ c.T, mult @ t.T  # (n_resamples, n_seeds)
    with np.errstate(invalid="ignore", divide="ignore"):
        acc = np.where(den > 0, num / np.where(den > 0, den, 1), np.nan)
    ok = ~np.isnan(acc).all(1)
    pooled = np.nanmean(acc[ok], axis=1)
    lo, hi = np.percentile(pooled, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


@torch.no_grad()
def predict(model: torch.nn.Module, config, data_dir: Path | str, split: str, batch_size: int = 64,
            transform=None) -> dict[str, np.ndarray]:
    """``{nlp_id: y_pred}``: probability of being FEASIBLE per variable (sigmoid of the model's logits).

    ``transform``, if given, maps each batch to the batch the model sees (a probe, see
    :func:`geometry_reliance`)."""
    src = load_source(config, data_dir, split)
    model.eval()
    out: dict[str, np.ndarray] = {}
    idx = list(range(len(src)))
    for k in range(0, len(idx), batch_size):
        b = src.batch(idx[k:k + batch_size])
        if transform is not None:
            b = transform(b)
        b = to_device(b, config.device)
        p = torch.sigmoid(forward(model, b)).cpu().numpy()
        ptr = b.ptr.cpu().numpy()
        for j, nid in enumerate(b.nlp_ids):
            out[nid] = p[ptr[j]:ptr[j + 1]]
    return out


def _without_geometry(batch):
    """The GNN batch with every geometry slot of ``z^0`` set to 0 (the one-hot class kept)."""
    x = batch.x.clone()
    x[:, len(VARIABLE_CLASSES):] = 0
    return replace(batch, x=x)


def geometry_reliance(pred: Mapping[str, np.ndarray], pred_blind: Mapping[str, np.ndarray],
                      threshold: float = 0.5) -> dict[str, float]:
    """How much a model's predictions depend on the geometry in ``z^0``.

    ``pred``: :func:`predict` as usual; ``pred_blind``: the same with every geometry slot of ``z^0``
    set to 0 (the class one-hot kept).  Returns ``mean_abs_change`` (mean over variables of
    ``|P(feasible) - P_blind(feasible)|``) and ``flipped_share`` (share of variables whose predicted
    class changes at ``threshold``).  A model that scores well while both are near 0 has learned
    the graph's structure, not the geometry (``baselines/README.md``: the ``se2`` GNN had 0.015).
    """
    a = np.concatenate([pred[k] for k in pred])
    b = np.concatenate([pred_blind[k] for k in pred])
    return {"mean_abs_change": float(np.mean(np.abs(a - b))) if a.size else 0.0,
            "flipped_share": float(np.mean((a < threshold) != (b < threshold))) if a.size else 0.0}


def evaluate_run(run_dir: Path | str, data_dir: Path | str, splits: Sequence[str] | None = None,
                 threshold: float = 0.5, write: bool = False, other_data: bool = False) -> dict:
    """``{split: Evaluator metrics}`` of a trained run (default: every split of the dataset).

    With ``write=True`` also saves them as ``<run_dir>/evaluation.json``, and the checksum of the
    dataset they were computed on (:func:`fnlp_bench.data.dataset_checksum`) as
    ``<run_dir>/evaluation.dataset`` (so a rerun of ``reproduce`` can tell a stale evaluation from
    a current one).  For the GNN each split also carries ``geometry_reliance``
    (:func:`geometry_reliance`).  The ``train`` split is
    scored whole (train and validation parts together: a fit diagnostic); the pseudo-split ``val``
    scores only its validation part (the held-out NLPs that early stopping used); ``test`` is the
    held-out Train-distribution split, the tables' "Train" column where a preset has it.  Each
    split's metrics carry ``per_nlp`` (Table I's counts per NLP, for the bootstrap interval).

    A run is scored only on the dataset it was trained on (the checksum its ``metrics.json``
    records), unless ``other_data`` (:func:`fnlp_bench.learn.check_run_data`).  Scores on other data
    are written beside, as ``evaluation-<checksum[:12]>.json`` / ``.dataset``, so they never replace
    the run's own ``evaluation.json``.
    """
    data_sha = dataset_checksum(data_dir)
    same_data = check_run_data(run_dir, data_sha, other_data=other_data)["same_data"]
    model, config = load_model(run_dir)
    if config.threads:
        torch.set_num_threads(int(config.threads))
    splits = list(splits) if splits is not None else dataset_splits(data_dir)
    ev = Evaluator(threshold=threshold)
    out = {}
    for s in splits:
        if s == "val":
            src = load_source(config, data_dir, "train")
            _, va = split_train_val(src, data_dir)
            out[s] = ev.evaluate_split(data_dir, "train", predict(model, config, data_dir, "train"),
                                       nlp_ids=[src.nlp_ids[i] for i in va])
            out[s]["split"] = "val"
        else:
            pred = predict(model, config, data_dir, s)
            out[s] = ev.evaluate_split(data_dir, s, pred)
            if config.model == "gnn":  # the rule and the MLPs have no z^0 geometry to hide
                out[s]["geometry_reliance"] = geometry_reliance(
                    pred, predict(model, config, data_dir, s, transform=_without_geometry), threshold)
    if write:
        name = "evaluation" if same_data else f"evaluation-{data_sha[:12]}"
        write_text_atomic(Path(run_dir) / f"{name}.json", json.dumps(out, indent=2, sort_keys=True) + "\n")
        write_text_atomic(Path(run_dir) / f"{name}.dataset", data_sha + "\n")
    return out

"""Benchmarks printed by ``fnlp-bench bench ...`` (JSON).  Timing lives here, never in tests.

``bench_solve``: on ``n`` random Train-size instances (2 robots, 3 blocks, 2 obstacles, 4–7
actions; instance ``i`` uses ``numpy.random.default_rng(seed + i)``), the full-NLP verdict time,
split by verdict (feasible / infeasible; infeasible split into certified-by-reach-bound and
solver-declared), and the time of small subgraphs (the variables of two consecutive keyframes
around one action).  Trust: every solver-declared infeasible verdict is re-solved with 10x the
restarts and a fresh seed; the share that turns feasible is reported.  Every feasible witness is
checked in PyBullet.

``bench_extract``: conflict extraction and labelling on the first ``n`` infeasible instances of
:func:`train_instance` (solver calls, times, certification; see its docstring).

``bench_cache``: the bookkeeping cost per verdict of :class:`~fnlp_bench.conflicts.CachedOracle`
(wall time of a verdict minus the time inside the oracle it wraps) with a trivial synthetic
oracle over ``n`` elements, under the algorithms that query it.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from fnlp_bench.bench.evaluator import predict
from fnlp_bench.conflicts import (CachedOracle, DeletionFilter, Expert, ModelGuided, QuickXplain, SyntheticOracle,
                                  enumerate_mis, extract, graph_components, label_nlp, random_mis_system)
from fnlp_bench.core import instance
from fnlp_bench.data import PROGRESS_DIR, SPLITS, generate, get_preset
from fnlp_bench.errors import UserError
from fnlp_bench.learn import load_model
from fnlp_bench.nlp import FactoredNLP, build_nlp
from fnlp_bench.solve import check_witness, limit_blas_threads, solve


def _stats(xs: list[float]) -> dict:
    if not xs:
        return {"n": 0, "median_ms": None, "p90_ms": None}
    a = np.asarray(xs) * 1000.0
    return {"n": len(xs), "median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90))}


def train_instance(i: int, robots: int = 2, blocks: int = 3, obstacles: int = 2, length=(4, 7)) -> FactoredNLP:
    """The NLP of the random instance of seed ``i`` (:func:`fnlp_bench.core.sampling.instance`; defaults:
    Train size, 2 robots, 3 blocks, 2 obstacles, 4-7 actions)."""
    return build_nlp(*instance(np.random.default_rng(i), robots=robots, blocks=blocks, obstacles=obstacles,
                               length=length))


def bench_solve(n: int = 50, seed: int = 0, trust: bool = True, restarts: int = 3) -> dict:
    limit_blas_threads()
    feas, inf_cert, inf_solver, small, build = [], [], [], [], []
    pyb_ok = 0
    trust_resolved = 0
    trust_flipped = 0
    t_start = time.perf_counter()
    for i in range(seed, seed + n):
        t0 = time.perf_counter()
        nlp = train_instance(i)
        build.append(time.perf_counter() - t0)
        r = solve(nlp, restarts=restarts, seed=i)
        if r.feasible:
            feas.append(r.solve_time_s)
            pyb_ok += int(check_witness(nlp, r.witness).ok)
        elif r.certificate:
            inf_cert.append(r.solve_time_s)
        else:
            inf_solver.append(r.solve_time_s)
            if trust:
                r2 = solve(nlp, restarts=10 * restarts, seed=10_000 + i)
                trust_resolved += 1
                trust_flipped += int(r2.feasible)
        rng = np.random.default_rng(i)
        t = int(rng.integers(1, nlp.n_keyframes))
        sub = [v.name for v in nlp.variables if v.t in (t - 1, t)]
        rs = solve(nlp, sub, restarts=restarts, seed=i)
        small.append(rs.solve_time_s)
    infeasible = inf_cert + inf_solver
    return {
        "benchmark": "solve",
        "instances": n,
        "seed": seed,
        "restarts": restarts,
        "infeasible_share": len(infeasible) / n,
        "feasible": _stats(feas),
        "infeasible": _stats(infeasible),
        "infeasible_certified": _stats(inf_cert),
        "infeasible_solver": _stats(inf_solver),
        "certified_share_of_infeasible": (len(inf_cert) / len(infeasible)) if infeasible else None,
        "small_subgraph_two_keyframes": _stats(small),
        "build_nlp": _stats(build),
        "pybullet_check_pass_share": (pyb_ok / len(feas)) if feas else None,
        "trust": {"resolved_with_10x_restarts": trust_resolved, "turned_feasible": trust_flipped,
                  "share_turned_feasible_of_solver_infeasible": (trust_flipped / trust_resolved) if trust_resolved else None,
                  "share_turned_feasible_of_all_infeasible": (trust_flipped / len(infeasible)) if infeasible else None},
        "wall_time_s": time.perf_counter() - t_start,
    }


def bench_infer(run_dir, data_dir, split: str = "train", repeats: int = 5, batch_size: int = 64,
                threads: int = 1) -> dict:
    """Batched inference throughput of a trained run on one split (NLPs per second).

    The split is loaded once (an untimed warm-up pass also builds the batches' caches), then
    :func:`fnlp_bench.bench.evaluator.predict` -- batching, forward pass, sigmoid, per-NLP split of the
    output -- is timed ``repeats`` times on ``threads`` torch threads; the median is reported.
    """
    torch.set_num_threads(int(threads))
    model, config = load_model(run_dir)
    n = len(predict(model, config, data_dir, split, batch_size=batch_size))
    times = []
    with torch.inference_mode():
        for _ in range(int(repeats)):
            t0 = time.perf_counter()
            predict(model, config, data_dir, split, batch_size=batch_size)
            times.append(time.perf_counter() - t0)
    med = float(np.median(times))
    return {"run": str(run_dir), "model": config.model, "split": split, "n_nlps": n, "batch_size": batch_size,
            "threads": int(threads), "repeats": int(repeats), "median_s": med,
            "nlps_per_s": n / med if med > 0 else None}


def bench_generate(preset: str = "paper", limit: int = 32, workers: int = 2, seed: int = 0,
                   splits: list[str] | None = None, out=None) -> dict:
    """Generation throughput of a preset, measured on its first NLPs, and the projected wall time.

    Generates the first ``limit`` NLPs of each split (whole shards, exactly the NLPs the full run
    makes first) into ``out`` (default: a temporary folder, deleted afterwards) with ``workers``
    processes.  Per split: ``core_s_per_nlp`` = the shards' wall times in their worker processes
    (generation, labelling, writing; one core each) over the NLPs, and ``nlps_per_core_minute``.
    ``projection`` scales each split's cost to the preset's full size: ``core_s`` in all and the
    wall time on ``workers`` processes, ``core_s / workers``.  ``parallel_efficiency`` (core-seconds
    over ``workers`` x wall) is that of this run; a few shards are dominated by load imbalance
    (full-size runs measured 97-98 %).  Per-NLP costs are heavy-tailed: a prefix of a few shards
    can be 30 % off the split's mean (``datasets/README.md`` calibrates the paper projection on
    the solver-call counts of a 2432-NLP prefix).
    """
    p = get_preset(preset)
    splits = list(splits or p.splits)  # a preset made before the test split has four
    tmp = None
    if out is None:
        tmp = Path(tempfile.mkdtemp(prefix="fnlp-bench-gen-"))
        folder = tmp
    else:
        folder = Path(out)
        if folder.exists() and any(folder.iterdir()):
            raise UserError(f"{folder} is not empty; a throughput benchmark needs a fresh folder (or omit --out)")
    try:
        t0 = time.perf_counter()
        generate(p.name, splits, folder, seed=seed, workers=workers, limit=limit)
        wall = time.perf_counter() - t0
        per_split, core_total = {}, 0.0
        for s in splits:
            n, core = 0, 0.0
            for marker in sorted((folder / PROGRESS_DIR).glob(f"{s}-*.done.json")):
                info = json.loads(marker.read_text())
                n += int(info["indices"][1]) - int(info["indices"][0])
                core += float(info["wall_s"])
            core_total += core
            per_split[s] = {"nlps": n, "core_s": core, "core_s_per_nlp": core / n if n else None,
                            "nlps_per_core_minute": 60.0 * n / core if core > 0 else None,
                            "preset_nlps": p.split(s).n}
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    eff = core_total / (workers * wall) if wall > 0 else None
    proj = sum(v["core_s_per_nlp"] * v["preset_nlps"] for v in per_split.values() if v["core_s_per_nlp"])
    return {
        "benchmark": "generate", "preset": p.name, "limit": int(limit), "workers": int(workers), "seed": int(seed),
        "wall_s": wall, "core_s": core_total, "parallel_efficiency": eff, "splits": per_split,
        "projection": {"core_s": proj, "wall_h_ideal": proj / workers / 3600.0},
    }


def _pct(xs: Sequence[float], q: float) -> float | None:
    return float(np.percentile(xs, q)) if len(xs) else None


def bench_extract(n: int = 50, seed: int = 0, max_mis: int = 10, *, budget_time_s: float | None = 60.0,
                  max_draws: int | None = None) -> dict:
    """Conflict extraction and labelling on the first ``n`` infeasible Train instances.

    Seeds ``seed, seed + 1, ...`` are drawn (:func:`train_instance`) and feasible ones
    (by a plain :func:`solve`) skipped.  Per instance: DeletionFilter, QuickXplain and
    Expert for one MIS each and :func:`label_nlp` (``max_mis``, ``budget_time_s``), each with
    a fresh cache.  Reports mean solver calls and median / p90 wall time per method,
    certification shares (labels and single-MIS methods), whether single-MIS results are
    among the labelled MIS when the enumeration was complete, the median label time, MIS
    count / size histograms and the share of labellings that hit the budget.
    """
    limit_blas_threads()
    t_start = time.perf_counter()
    methods = ("deletion", "quickxplain", "expert")
    per: dict[str, dict[str, list]] = {m: {"calls": [], "wall": [], "certified": [], "in_labels": []}
                                       for m in methods}
    label_time, n_mis, sizes, budget_hit, certified, complete = [], [], [], [], [], []
    seeds_used: list[int] = []
    skipped_feasible = 0
    i = seed
    limit = max_draws if max_draws is not None else 20 * n + 100
    while len(seeds_used) < n and i < seed + limit:
        nlp = train_instance(i)
        if solve(nlp).feasible:
            skipped_feasible += 1
            i += 1
            continue
        seeds_used.append(i)
        lab = label_nlp(nlp, max_mis=max_mis, budget_time_s=budget_time_s)
        label_time.append(lab.stats.wall_time_s)
        n_mis.append(len(lab.mis))
        sizes.extend(len(x) for x in lab.mis)
        budget_hit.append(lab.budget_hit)
        certified.extend(lab.certified)
        complete.append(lab.complete)
        label_set = {frozenset(x) for x in lab.mis}
        for m in methods:
            r = extract(nlp, m)
            per[m]["calls"].append(r["calls"]["total"])
            per[m]["wall"].append(r["wall_time_s"])
            per[m]["certified"].extend(r["certified"])
            if lab.complete and r["conflicts"]:
                per[m]["in_labels"].append(frozenset(r["conflicts"][0]) in label_set)
        i += 1
    methods_out = {}
    for m in methods:
        d = per[m]
        methods_out[m] = {
            "mean_calls": float(np.mean(d["calls"])) if d["calls"] else None,
            "median_wall_time_s": _pct(d["wall"], 50),
            "p90_wall_time_s": _pct(d["wall"], 90),
            "certified_share": float(np.mean(d["certified"])) if d["certified"] else None,
            "in_complete_labels_share": float(np.mean(d["in_labels"])) if d["in_labels"] else None,
        }

    def hist(xs):
        vals, cnt = np.unique(np.asarray(xs, dtype=int), return_counts=True)
        return {str(int(v)): int(c) for v, c in zip(vals, cnt)}

    return {
        "n": len(seeds_used),
        "seed": seed,
        "max_mis": max_mis,
        "budget_time_s": budget_time_s,
        "seeds": seeds_used,
        "skipped_feasible": skipped_feasible,
        "labels": {
            "certified_share": float(np.mean(certified)) if certified else None,
            "n_mis_total": int(sum(n_mis)),
            "median_label_time_s": _pct(label_time, 50),
            "p90_label_time_s": _pct(label_time, 90),
            "max_label_time_s": float(max(label_time)) if label_time else None,
            "mis_count_hist": hist(n_mis),
            "mis_size_hist": hist(sizes),
            "complete_share": float(np.mean(complete)) if complete else None,
            "budget_hit_share": float(np.mean(budget_hit)) if budget_hit else None,
        },
        "methods": methods_out,
        "wall_time_s": time.perf_counter() - t_start,
    }


class _TimedOracle:
    """A wrapped oracle that adds up the time spent inside it."""

    def __init__(self, inner) -> None:
        self.inner, self.seconds = inner, 0.0
        self.supports_warm_start = inner.supports_warm_start

    def __call__(self, subset, warm_start=None):
        t0 = time.perf_counter()
        try:
            return self.inner(subset) if warm_start is None else self.inner(subset, warm_start)
        finally:
            self.seconds += time.perf_counter() - t0

    def witness_satisfies(self, witness, subset):
        t0 = time.perf_counter()
        try:
            return self.inner.witness_satisfies(witness, subset)
        finally:
            self.seconds += time.perf_counter() - t0


def _timed_cache(mis, n: int, per_call: list[float]) -> CachedOracle:
    inner = _TimedOracle(SyntheticOracle(mis, universe=range(n)))
    cache = CachedOracle(inner)
    verdict = cache.verdict

    def timed(subset):  # a verdict's own cost: its wall time less the wrapped oracle's
        inside, t0 = inner.seconds, time.perf_counter()
        v = verdict(subset)
        per_call.append((time.perf_counter() - t0) - (inner.seconds - inside))
        return v

    cache.verdict = timed
    return cache


def bench_cache(n: int = 1000, systems: int = 5, sizes: Sequence[int] = (3, 8), seed: int = 0) -> dict:
    """:class:`CachedOracle` overhead per verdict (microseconds) at ground-set size ``n``.

    For each MIS size ``k`` in ``sizes``: ``systems`` random one-MIS systems (a trivial
    :class:`SyntheticOracle`), solved by DeletionFilter, QuickXplain, Expert and Alg. 1
    (ModelGuided), plus an exact enumeration of 3-MIS systems; every result is checked against the
    planted MIS.  Reported: median / mean overhead per verdict per algorithm and pooled, and the
    oracle calls and cache hits (deterministic: the same on every machine)."""
    rng = np.random.default_rng(seed)
    rows: dict[str, dict] = {}
    pooled: list[float] = []
    for k in sizes:
        for name in ("DeletionFilter", "QuickXplain", "Expert", "ModelGuided", "enumerate"):
            per_call: list[float] = []
            calls = hits = 0
            for _ in range(systems):
                mis = random_mis_system(rng, n, 3 if name == "enumerate" else 1,
                                        (2, 4) if name == "enumerate" else k, spread=12 if name == "enumerate" else 2 * k + 2)
                o = _timed_cache(mis, n, per_call)
                if name == "DeletionFilter":
                    ok = DeletionFilter(o).compute(range(n)) == mis[0]
                elif name == "QuickXplain":
                    ok = QuickXplain(o).compute(range(n)) == mis[0]
                elif name == "Expert":
                    ok = Expert(o, time_of=lambda i: i * 8 // n).compute(range(n)) == mis[0]
                elif name == "ModelGuided":
                    members = set().union(*mis)
                    scores = {i: (0.1 if i in members else 0.9) + float(rng.normal(0.0, 0.1)) for i in range(n)}
                    edges = [(i, i + 1) for i in range(n - 1)] + [e for m in mis for e in zip(sorted(m), sorted(m)[1:])]
                    ok = ModelGuided(o, scores, components=graph_components(edges)).compute(range(n)) == mis[0]
                else:
                    found = enumerate_mis(o, range(n), max_mis=None).mis
                    ok = sorted(map(sorted, found)) == sorted(map(sorted, mis))
                if not ok:
                    raise AssertionError(f"bench_cache: {name} missed the planted MIS (n={n}, k={k})")
                calls += o.stats.calls
                hits += o.stats.cache_hits
            pooled += per_call
            us = np.asarray(per_call) * 1e6
            rows[f"{name} k={k}" if name != "enumerate" else f"enumerate 3 MIS ({k})"] = {
                "verdicts": len(per_call), "calls": calls, "cache_hits": hits,
                "median_us": float(np.median(us)), "mean_us": float(np.mean(us))}
    us = np.asarray(pooled) * 1e6
    return {"benchmark": "cache", "n": n, "systems": systems, "sizes": list(sizes), "seed": seed,
            "median_us": float(np.median(us)), "mean_us": float(np.mean(us)), "target_median_us": 40.0,
            "algorithms": rows}

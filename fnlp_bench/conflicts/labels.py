"""MIS labels of one NLP: :func:`label_nlp` and its :class:`Labels`.

LABELS
    :func:`label_nlp` enumerates up to ``max_mis`` MIS with MARCO
    (:func:`~fnlp_bench.conflicts.enumeration.enumerate_mis`), shrinking each MARCO candidate by a
    time-window search followed by QuickXplain (:func:`label_reducer`), and certifies each one
    with :func:`~fnlp_bench.conflicts.certify.certify_mis` (``require_witness=True``): the MIS has
    an infeasible verdict and every one-variable-smaller subgraph a witness.  ``y[i] = 0`` iff
    variable ``i`` (in ``nlp.variables`` order) lies in some found MIS.  ``complete`` means it
    was proven that no other MIS exists (relative to the solver's verdicts; see CAVEAT in
    :mod:`~fnlp_bench.conflicts.solver_oracle`).  Each MIS found passes the guard of
    :mod:`~fnlp_bench.conflicts.guard` and, when large, a re-solve with more restarts.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from fnlp_bench.conflicts.cache import CachedOracle
from fnlp_bench.conflicts.certify import certify_mis
from fnlp_bench.conflicts.enumeration import enumerate_mis
from fnlp_bench.conflicts.expert import Expert
from fnlp_bench.conflicts.guard import refuted_by_neighbour_witness
from fnlp_bench.conflicts.oracle import Stats
from fnlp_bench.conflicts.quickxplain import QuickXplain
from fnlp_bench.conflicts.solver_oracle import SolverOracle, keyframe_of, variable_key
from fnlp_bench.nlp import FactoredNLP
from fnlp_bench.solve import DEFAULT_RESTARTS, solve

LARGE_MIS = 12  #: variables; larger labelled conflicts are re-solved before they are kept
RECHECK_FACTOR = 10  #: restart multiplier of that re-solve

__all__ = ["Labels", "label_nlp", "label_reducer", "LARGE_MIS", "RECHECK_FACTOR"]


@dataclass
class Labels:
    """MIS labels of one NLP (see LABELS in the module docstring).

    ``y``: int8 per variable in ``nlp.variables`` order, 0 = in some found MIS.
    ``certified[i]``: ``mis[i]`` passed :func:`certify_mis` (with witnesses).  ``stats``:
    all oracle traffic of the labelling (full check, enumeration, certification);
    ``stats.wall_time_s`` is the wall time of the whole call.
    """

    feasible: bool
    mis: list[frozenset[str]]
    y: np.ndarray
    certified: list[bool]
    complete: bool
    budget_hit: bool
    stats: Stats
    stopped_by: str | None = None
    enumeration_stats: Stats = field(default_factory=Stats)
    dropped_false_mis: int = 0  #: large "MIS" dropped because a re-solve found a witness

    def as_dict(self) -> dict:
        return {
            "feasible": self.feasible,
            "mis": [sorted(m) for m in self.mis],
            "y": [int(v) for v in self.y],
            "certified": list(self.certified),
            "complete": self.complete,
            "budget_hit": self.budget_hit,
            "stopped_by": self.stopped_by,
            "dropped_false_mis": self.dropped_false_mis,
            "stats": _stats_dict(self.stats),
        }


def _stats_dict(st: Stats) -> dict:
    return {
        "calls": st.calls,
        "calls_feasible": st.calls_feasible,
        "calls_infeasible": st.calls_infeasible,
        "cache_hits": st.cache_hits,
        "witness_hits": st.witness_hits,
        "solver_time_s": float(st.solver_time_s),
        "wall_time_s": float(st.wall_time_s),
    }


def label_reducer(nlp: FactoredNLP):
    """The shrink step of labelling (a factory for ``reduce=``): localise a time window, then
    QuickXplain inside it.

    An :class:`~fnlp_bench.conflicts.Expert` with no relaxation: per connected component of
    the candidate, binary search for the smallest infeasible time prefix ``t <= T`` and then the
    latest start ``T0`` keeping ``T0 <= t <= T`` infeasible, and QuickXplain on that window.
    Every question is a subgraph of the candidate, so the result is a MIS of it like plain
    QuickXplain's -- but the QuickXplain questions are a few keyframes instead of the whole
    sequence, which makes them several times cheaper to solve.
    """
    return lambda o: Expert(o, time_of=keyframe_of(nlp), relaxations=[], components=nlp.connected_components,
                            reduce=QuickXplain, key=variable_key(nlp))


def label_nlp(nlp: FactoredNLP, max_mis: int | None = 10, budget_calls: int | None = None,
              budget_time_s: float | None = None, seed: int = 0, *, restarts: int = DEFAULT_RESTARTS,
              cached: CachedOracle | None = None, search_restarts: int | None = None,
              recheck_larger_than: int | None = None) -> Labels:
    """Enumerate and certify up to ``max_mis`` MIS of ``nlp`` (MARCO + windowed QuickXplain).

    Budgets bound the enumeration (solver calls / seconds); the full-NLP check and the
    certification of the MIS found run outside them.  ``seed``/``restarts`` go to
    :class:`SolverOracle`; ``cached`` lets the caller share a cache.

    Restarts: the whole NLP's verdict uses ``restarts``; the enumeration's questions use
    ``search_restarts`` (default ``restarts - 1``, at least 1: the last restart, a perturbed
    seed, almost never turns a verdict) and every MIS found is re-solved with the full
    ``restarts`` before it is kept -- so each labelled MIS has an infeasible verdict of the
    same standard as the NLP's own, and a candidate that solves is dropped (counted in
    ``dropped_false_mis``, ``complete`` becomes False).  A caller's ``cached`` is used as is.
    Every MIS of more than ``recheck_larger_than`` variables is then re-solved with
    ``RECHECK_FACTOR`` x the restarts and a fresh seed (None: ``LARGE_MIS``; 0: every MIS).
    """
    if recheck_larger_than is None:
        recheck_larger_than = LARGE_MIS
    t0 = time.perf_counter()
    own = cached is None
    if cached is None:
        cached = CachedOracle(SolverOracle(nlp, restarts=restarts, seed=seed))
    before = cached.stats.copy()
    names = nlp.variable_names
    n = len(names)
    if cached.feasible(names):
        st = cached.stats - before
        st.wall_time_s = time.perf_counter() - t0
        return Labels(True, [], np.ones(n, dtype=np.int8), [], True, False, st)
    sr = max(1, restarts - 1) if search_restarts is None else int(search_restarts)
    if own and sr < restarts:
        cached.oracle.restarts = sr  # the cache keeps the whole NLP's full-restart verdict
    res = enumerate_mis(cached, names, max_mis=max_mis, reduce=label_reducer(nlp), budget_calls=budget_calls,
                        budget_time_s=budget_time_s, key=variable_key(nlp))
    if own:
        cached.oracle.restarts = restarts  # checks and certification at the full standard
    mis = sorted(res.mis, key=lambda m: sorted(nlp._index[v] for v in m))
    # Large conflicts are suspicious: a local solver misses solutions of big subgraphs more often
    # than of small ones, and a miss on a big feasible set then looks like a big "MIS" whose
    # one-smaller subsets all solve.  Re-solve every MIS larger than recheck_larger_than variables
    # (default LARGE_MIS) with RECHECK_FACTOR x the restarts and a fresh seed; drop it if a witness
    # turns up.
    complete = res.complete
    dropped = 0
    kept = []

    def feasible_after_recheck() -> Labels:
        st = cached.stats - before
        st.wall_time_s = time.perf_counter() - t0
        return Labels(True, [], np.ones(n, dtype=np.int8), [], True, False, st, "recheck", res.stats,
                      dropped_false_mis=dropped)

    for m in mis:
        w = refuted_by_neighbour_witness(nlp, cached, m, seed)
        if w is not None:
            dropped += 1
            # the false conflict's witness may extend to the whole NLP
            full = len(m) == n or solve(nlp, restarts=1, seed=seed + 2, warm_start=w, staged=False).feasible
            if full:
                return feasible_after_recheck()
            complete = False
            continue
        if own and sr < restarts and len(m) < n:  # the enumeration judged m with fewer restarts
            r = solve(nlp, sorted(m, key=nlp._index.__getitem__), restarts=restarts, seed=seed)
            if r.feasible:
                dropped += 1
                complete = False
                continue
        if len(m) > recheck_larger_than:
            r = solve(nlp, sorted(m, key=nlp._index.__getitem__), restarts=RECHECK_FACTOR * restarts,
                      seed=seed + 7919)
            if r.feasible:
                dropped += 1
                if len(m) == n:  # the whole NLP was a solver miss: it is feasible
                    return feasible_after_recheck()
                complete = False
                continue
        kept.append(m)
    mis = kept
    certified = [certify_mis(cached, m, require_witness=True) for m in mis]
    y = np.ones(n, dtype=np.int8)
    for m in mis:
        for v in m:
            y[nlp._index[v]] = 0
    st = cached.stats - before
    st.wall_time_s = time.perf_counter() - t0
    if not mis:  # every conflict found was a solver miss; the NLP's verdict itself is unproven
        complete = False
    return Labels(False, mis, y, certified, complete, res.budget_hit, st, res.stopped_by, res.stats,
                  dropped_false_mis=dropped)

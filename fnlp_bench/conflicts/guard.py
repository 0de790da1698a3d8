"""The guard against local-solver misses: :func:`refuted_by_neighbour_witness` and
:class:`NeighbourGuard`.

A local solver can miss the solution of a subgraph ``G[M]`` from its default starts while every
one-smaller subgraph solves, so a "conflict" may be a false infeasible verdict.  Solving ``G[M]``
from the witness of a one-smaller subgraph is cheap and usually decisive; labelling
(:func:`~fnlp_bench.conflicts.labels.label_nlp`), one-shot extraction
(:func:`~fnlp_bench.conflicts.methods.extract`) and Table III use it.
"""

from __future__ import annotations

import time
from typing import Any, Iterable

from fnlp_bench.conflicts.base import MISAlgorithm
from fnlp_bench.conflicts.cache import CachedOracle
from fnlp_bench.nlp import FactoredNLP
from fnlp_bench.solve import solve

__all__ = ["refuted_by_neighbour_witness", "solve_from_witness", "refuted_by_restarts", "GUARD_CHECKS", "VERIFY_SEED_OFFSET",
           "NeighbourGuard"]


def refuted_by_neighbour_witness(nlp: FactoredNLP, cached: CachedOracle, m: frozenset[str], seed: int,
                                  count: bool = False, max_checks: int | None = None) -> dict | None:
    """A witness of ``G[m]`` found from the witness of some ``G[m - {v}]``, else None.

    A local solver can miss the solution of ``G[m]`` from its default starts while every
    one-smaller subgraph solves; the witness of ``G[m - {v}]`` (plus ``v``'s seed value) violates
    only the constraints at ``v``, so a solve from it is cheap and usually decisive.  Each
    ``G[m - {v}]`` is asked through the cache (its witness is the one certification uses).
    ``count``: add the solves from witnesses to ``cached.stats`` (they bypass the cache);
    ``max_checks``: try only the first that many ``v`` (in variable order).
    """
    order = sorted(m, key=nlp._index.__getitem__)
    for v in order[:max_checks]:
        rest = frozenset(m - {v})
        if not rest:
            continue
        ver = cached.verdict(rest)
        if not ver.feasible or ver.witness is None:
            return None  # not even minimal: leave it to certification
        w = solve_from_witness(nlp, cached, order, ver.witness, seed, count=count)
        if w is not None:
            return w
    return None


def solve_from_witness(nlp: FactoredNLP, cached: CachedOracle, names, witness: dict, seed: int,
                       count: bool = True) -> dict | None:
    """One solve of ``G[names]`` started from ``witness`` (the rest from ``nlp.x0``): its witness,
    else None.  ``count``: add the solve to ``cached.stats`` (it bypasses the cache)."""
    r = solve(nlp, list(names), restarts=1, seed=seed + 1, warm_start=dict(witness), staged=False)
    if count:
        cached.count_external_call(r.feasible, r.solve_time_s)
    return r.witness if r.feasible else None


#: seed offset of :func:`refuted_by_restarts` (its starts differ from the extraction's own)
VERIFY_SEED_OFFSET = 7


def refuted_by_restarts(nlp: FactoredNLP, cached: CachedOracle, m: frozenset[str], seed: int,
                        restarts: int) -> dict | None:
    """A witness of ``G[m]`` from ``restarts`` fresh random starts (seeds other than the
    extraction's, no staged start), else None.  The solve bypasses the cache and is counted as its
    call.

    The neighbour check misses a conflict whose one-smaller witnesses are far from every solution
    of ``G[m]``; random starts find those.  No staged start: a staged solve gives up on the first
    time prefix it misses, and on the planner's false conflicts plain restarts found witnesses
    more often, and faster (leaderboard/quick-v6/NOTES.md)."""
    order = sorted(m, key=nlp._index.__getitem__)
    r = solve(nlp, order, restarts=int(restarts), seed=seed + VERIFY_SEED_OFFSET, staged=False)
    cached.count_external_call(r.feasible, r.solve_time_s)
    return r.witness if r.feasible else None


#: one-smaller subgraphs whose witnesses :class:`NeighbourGuard` tries (None = all): a refuted
#: conflict usually solves from the first; the full check stays in the post-hoc certification
GUARD_CHECKS = 2


class NeighbourGuard(MISAlgorithm):
    """An extraction method with labelling's guard against local-solver misses.

    After ``inner.compute`` returns a conflict ``M``, :func:`refuted_by_neighbour_witness` tries
    to solve ``G[M]`` from the witness of a one-smaller subgraph (the first ``max_checks`` of
    them).  If one succeeds, ``M`` was a false infeasible verdict: it is recorded feasible in the
    cache (dropping the contradicted infeasible entries) and ``inner`` runs again on the same
    cache, at most ``max_repairs`` times.
    ``verify_restarts``: when the neighbour check does not refute ``M``, also solve ``G[M]`` from
    that many fresh starts (:func:`refuted_by_restarts`; 0 = no such check).  The planner uses it:
    a false conflict there prunes every candidate that contains it.
    The guard's solves are counted as solver calls of the cache and its time is in ``stats``.
    ``repairs`` tells how many conflicts were refuted during the last ``compute``.  With
    ``verify_restarts``, ``refuted`` tells whether the conflict it returned was refuted too (after
    ``max_repairs`` repairs; ``refuted_witness`` is that witness, also recorded in the cache), and
    ``verify_calls`` / ``verify_time_s`` what its restart checks cost (part of ``stats``).
    Without it, behaviour is that of labelling and Table III, unchanged.
    """

    def __init__(self, inner: MISAlgorithm, nlp: FactoredNLP, seed: int = 0, max_repairs: int = 3,
                 max_checks: int | None = GUARD_CHECKS, verify_restarts: int = 0) -> None:
        super().__init__(inner.oracle, key=inner.key)
        self.inner = inner
        self.nlp = nlp
        self.seed = int(seed)
        self.max_repairs = int(max_repairs)
        self.max_checks = max_checks
        self.verify_restarts = int(verify_restarts)
        self.repairs, self.verify_calls, self.verify_time_s = 0, 0, 0.0
        self.refuted, self.refuted_witness = False, None

    def __getattr__(self, name: str) -> Any:  # reducer, relaxed_stats, used_start, ... of inner
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def compute(self, elements: Iterable, **kw: Any) -> frozenset | None:  # type: ignore[override]
        with self._measure():
            self.repairs, self.verify_calls, self.verify_time_s = 0, 0, 0.0
            self.refuted, self.refuted_witness = False, None
            m = self.inner.compute(elements, **kw)
            while m is not None:
                w = refuted_by_neighbour_witness(self.nlp, self.oracle, frozenset(m), self.seed, count=True,
                                                 max_checks=self.max_checks)
                if w is None and self.verify_restarts > 0:
                    t0 = time.perf_counter()
                    w = refuted_by_restarts(self.nlp, self.oracle, frozenset(m), self.seed, self.verify_restarts)
                    self.verify_calls += 1
                    self.verify_time_s += time.perf_counter() - t0
                if w is None:
                    break
                if self.repairs >= self.max_repairs:
                    if self.verify_restarts > 0:  # the planner's guard: never hand on a known false conflict
                        self.refuted = True
                        self.oracle.record_feasible(m, w)
                        self.refuted_witness = w
                    break
                self.repairs += 1
                self.oracle.record_feasible(m, w)
                m = self.inner.compute(elements, **kw)
            return m

    def _shrink(self, x: frozenset) -> frozenset:
        return self.inner._shrink(x)

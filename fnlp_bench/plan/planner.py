"""The conflict-driven planner (paper §V-E, in the spirit of the GraphNLP planner): :func:`plan`.

Candidates come shortest first from :class:`~fnlp_bench.plan.search.CandidateSearch`.  Each one's
keyframe NLP is solved; a feasible one is the plan (its witness re-checked with PyBullet by
:func:`~fnlp_bench.solve.check_witness`).  An infeasible one goes to conflict extraction with the
chosen method (:data:`PLANNER_METHODS`, names of the :data:`fnlp_bench.conflicts.METHODS`
registry; the GNN methods score the candidate with a trained run), under the same guard against
solver misses as Table III (:class:`~fnlp_bench.conflicts.NeighbourGuard`); the conflict's
:class:`~fnlp_bench.plan.conflictdb.Pattern` enters the :class:`~fnlp_bench.plan.conflictdb.ConflictDB`
and the search abandons the shortest prefix of the candidate that contains it.  Every later prefix
that contains a stored pattern is pruned without solving, with all its extensions.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, NamedTuple, Sequence

import numpy as np

from fnlp_bench.conflicts import CachedOracle, Expert, NeighbourGuard, SolverOracle, Stats, make_algorithm
from fnlp_bench.conflicts.guard import solve_from_witness
from fnlp_bench.core.actions import Action, initial_state, next_grasp_modes, parse_actions, successor
from fnlp_bench.core.goals import Goal
from fnlp_bench.core.scene import Scene
from fnlp_bench.errors import UserError, suggest
from fnlp_bench.nlp import build_nlp
from fnlp_bench.plan.conflictdb import ConflictDB, PrefixIndex, pattern_of
from fnlp_bench.plan.search import TOP_ONLY, CandidateSearch, check_grasp_modes
from fnlp_bench.solve import DEFAULT_RESTARTS, check_witness, limit_blas_threads, solve

__all__ = ["PLANNER_METHODS", "GNN_METHODS", "PLANNER_OPTIONS", "PlanResult", "plan", "planner_method",
           "planner_options", "verify_pruned"]

#: planner method name -> :func:`fnlp_bench.conflicts.make_algorithm` method
PLANNER_METHODS: dict[str, str] = {
    "gnn+e": "model+e",
    "gnn+g1": "model+g1",
    "expert": "expert",
    "general1": "deletion",
    "general2": "quickxplain",
}
GNN_METHODS = frozenset({"gnn+e", "gnn+g1"})
DEFAULT_MAX_LENGTH = 10
#: pruned prefixes kept per run for the soundness check (:func:`verify_pruned`)
MAX_PRUNED_SAMPLES = 400
#: prefix states and transitions whose index entries the pruner keeps (each cleared when exceeded)
MAX_CACHED_PREFIXES = 200_000
#: fresh starts a conflict must resist before it enters the database (the guard's
#: ``verify_restarts``): a false conflict prunes every candidate that contains it, so one more
#: solve of the (small) conflict is worth its cost.  On tamp-val-v1, 3 and 10 make the same solves,
#: plans and stored conflicts, and 3 costs a third (leaderboard/quick-v7/NOTES.md); 10 was first set
#: while looking at tamp-v2 (leaderboard/quick-v6/NOTES.md).
VERIFY_RESTARTS = 3
#: fresh starts of each pruned prefix in :func:`verify_pruned` (the table's soundness count): more
#: than a conflict had to resist, so the count can catch what the planner's own check let through
PRUNED_CHECK_RESTARTS = 10
#: the extraction oracle's staged start (``solve(..., staged=)``; on, as in labelling and Table III).
#: A staged solve answers "infeasible" at the first time prefix it misses; without it (False) the
#: tamp-v2 table changes both ways (leaderboard/quick-v6/tamp-unstaged/, NOTES.md): faster on
#: +Robots, slower on +Blocks, more goals solved, more plans later in search order.
EXTRACTION_STAGED = True
#: restarts of conflict extraction's questions (None: the candidate solve's ``restarts``), the
#: planner's counterpart of a preset's ``search_restarts``: every conflict is checked by the guard
#: (neighbour witnesses, :data:`VERIFY_RESTARTS` fresh starts) before it is stored.
EXTRACTION_RESTARTS: int | None = None
#: fresh starts of :func:`recheck_conflicts` (10x the check a conflict passed before it was stored),
#: and the offset of their seeds (starts that neither extraction nor that check made)
RECHECK_RESTARTS = 30
RECHECK_SEED_OFFSET = 1000
#: the settings of :func:`plan` a planner table may vary (``fnlp-bench tamp`` options), with defaults
PLANNER_OPTIONS: dict[str, object] = {"extraction_restarts": EXTRACTION_RESTARTS, "verify_restarts": VERIFY_RESTARTS,
                                      "extraction_staged": EXTRACTION_STAGED}


def planner_options(options: Mapping[str, object] | None = None) -> dict[str, object]:
    """:data:`PLANNER_OPTIONS` updated with ``options`` (an unknown name is a UserError)."""
    out = dict(PLANNER_OPTIONS)
    for k, v in (options or {}).items():
        if k not in out:
            raise UserError(f"unknown planner option {k!r}{suggest(k, out)}; use one of {', '.join(out)}")
        out[k] = v
    return out


def planner_method(name: str) -> str:
    m = str(name).strip().lower()
    if m not in PLANNER_METHODS:
        raise UserError(f"unknown planner method {name!r}{suggest(m, PLANNER_METHODS)}; "
                        f"use one of {', '.join(PLANNER_METHODS)}")
    return m


@dataclass
class PlanResult:
    """What :func:`plan` found and what it cost (``summary()`` is JSON-ready)."""

    status: str  #: ``plan`` | ``no-plan`` (every candidate up to ``max_length`` refuted) | ``budget``
    method: str
    goal: str
    max_length: int
    grasp_modes: tuple[str, ...] = TOP_ONLY
    plan: tuple[Action, ...] | None = None
    witness: dict | None = None
    check: dict | None = None
    candidates_generated: int = 0
    candidates_pruned: int = 0
    candidates_solved: int = 0
    prefixes_pruned: int = 0
    nodes: int = 0
    extraction_nlps: int = 0
    extraction_time_s: float = 0.0
    verification_nlps: int = 0
    verification_time_s: float = 0.0
    inference_time_s: float = 0.0
    candidate_solve_time_s: float = 0.0
    prune_time_s: float = 0.0
    total_time_s: float = 0.0
    extractions: int = 0
    extractions_without_conflict: int = 0
    conflicts_refuted: int = 0
    conflicts: list[dict] = field(default_factory=list)
    exhausted_lengths: list[int] = field(default_factory=list)
    pruned_samples: list[tuple[str, ...]] = field(default_factory=list)

    @property
    def length(self) -> int | None:
        return None if self.plan is None else len(self.plan)

    def summary(self) -> dict:
        return {
            "status": self.status, "method": self.method, "goal": self.goal, "max_length": self.max_length,
            "grasp_modes": list(self.grasp_modes),
            "plan": None if self.plan is None else [str(a) for a in self.plan], "length": self.length,
            "check": self.check,
            "candidates_generated": self.candidates_generated, "candidates_pruned": self.candidates_pruned,
            "candidates_solved": self.candidates_solved, "prefixes_pruned": self.prefixes_pruned,
            "nodes": self.nodes, "extraction_nlps": self.extraction_nlps,
            "extraction_time_s": self.extraction_time_s, "verification_nlps": self.verification_nlps,
            "verification_time_s": self.verification_time_s, "inference_time_s": self.inference_time_s,
            "candidate_solve_time_s": self.candidate_solve_time_s, "prune_time_s": self.prune_time_s,
            "total_time_s": self.total_time_s, "extractions": self.extractions,
            "extractions_without_conflict": self.extractions_without_conflict,
            "conflicts_refuted": self.conflicts_refuted,
            "conflicts_learned": len(self.conflicts), "conflicts": self.conflicts,
            "exhausted_lengths": self.exhausted_lengths,
        }


class _Pruner:
    """The search's ``prune`` hook: keeps a :class:`PrefixIndex` of the current prefix in sync and
    asks the database for a pattern that ends at its newest keyframe.

    The index entries of keyframe ``t`` are a function of the *transition* into it: action ``t``,
    the symbolic state before it, the grasp mode of every held object and the set of objects moved
    so far (``build_nlp`` reads nothing else for the constraints whose newest keyframe is ``t``; a
    keyframe index enters only the entries' keyframe tuples, stored relative to ``t``).  So they are
    cached per transition, and an NLP (only its keyframe ``t``: ``build_nlp(..., from_keyframe=t)``)
    is built only for a transition not seen before, whatever the history that led to it (tested
    against full builds in tests/plan/test_planner.py), with their keys as ids of the database's
    key table.

    Iterative deepening visits a prefix again at every larger bound; the database only grows, so
    a prefix is matched only against the patterns stored since its last check (``checked``: prefix
    -> patterns it was checked against, -1 once pruned)."""

    def __init__(self, scene: Scene, db: ConflictDB, result: PlanResult) -> None:
        self.scene, self.db, self.result = scene, db, result
        self.index = db.new_index()
        self.checked: dict[tuple[Action, ...], int] = {}
        self.prefix: tuple[Action, ...] = ()
        self.by_transition: dict[tuple, list[tuple]] = {}
        self.shifted: dict[tuple, list[tuple]] = {}  # (transition, t) -> its entries at keyframe t
        self.states: dict[tuple[Action, ...], tuple] = {}
        self.memo: dict[int, object] = {}  # canonical forms of shared parameter arrays
        self.builds = 0

    def _state(self, prefix: tuple[Action, ...]) -> tuple:
        """(symbolic state, grasp modes of held objects, objects moved) after ``prefix``."""
        hit = self.states.get(prefix)
        if hit is None:
            if len(self.states) > MAX_CACHED_PREFIXES:
                self.states.clear()
            if not prefix:
                hit = (initial_state(self.scene), frozenset(), frozenset())
            else:
                st, modes, moved = self._state(prefix[:-1])
                a = prefix[-1]
                m = next_grasp_modes(dict(modes), a)
                hit = (successor(st, a), frozenset(m.items()), moved | {a.obj})  # the search's actions
            self.states[prefix] = hit
        return hit

    def entries(self, prefix: tuple[Action, ...], t: int) -> list[tuple]:
        """The :class:`PrefixIndex` entries of keyframe ``t`` of ``prefix`` (``t <= len(prefix)``),
        keys as ids of the database's key table."""
        key = ("start",) if t == 0 else (prefix[t - 1], *self._state(prefix[:t - 1]))
        hit = self.shifted.get((key, t))
        if hit is not None:
            return hit
        rel = self.by_transition.get(key)
        if rel is None:
            if len(self.by_transition) > MAX_CACHED_PREFIXES:
                self.by_transition.clear()
            self.builds += 1
            tail = build_nlp(self.scene, prefix[:t], x0=False, from_keyframe=t)
            if len(self.memo) > MAX_CACHED_PREFIXES:
                self.memo.clear()
            ent = PrefixIndex.keyframe_entries(tail, [t], memo=self.memo)[t]
            rel = [(self.db.intern(k), tuple(x - t for x in times)) for k, times in ent]
            self.by_transition[key] = rel
        if len(self.shifted) > MAX_CACHED_PREFIXES:
            self.shifted.clear()
        out = self.shifted[(key, t)] = [(k, tuple(x + t for x in times)) for k, times in rel]
        return out

    def __call__(self, prefix: tuple[Action, ...]) -> bool:
        n_db = len(self.db)
        if not n_db:
            return False
        seen = self.checked.get(prefix, 0)
        if seen == -1:
            return True
        if seen == n_db:
            return False
        t0 = time.perf_counter()
        common = 0
        n = min(len(prefix), len(self.prefix), self.index.n_keyframes - 1)
        while common < n and prefix[common] == self.prefix[common]:
            common += 1
        self.index.truncate(common + 1)  # keyframes 0..common
        for t in range(self.index.n_keyframes, len(prefix) + 1):
            self.index.add_entries(t, self.entries(prefix, t))
        self.prefix = prefix
        hit = self.db.first_match(self.index, since=seen) is not None
        if len(self.checked) > MAX_CACHED_PREFIXES:
            self.checked.clear()
        self.checked[prefix] = -1 if hit else n_db
        if hit and len(self.result.pruned_samples) < MAX_PRUNED_SAMPLES:
            self.result.pruned_samples.append(tuple(str(a) for a in prefix))
        self.result.prune_time_s += time.perf_counter() - t0
        return hit


class _Extraction(NamedTuple):
    """What :func:`_extract` returns (``verify_*``: the guard's restart checks, inside ``calls`` and
    ``wall_s``)."""

    conflict: frozenset | None
    calls: int
    wall_s: float
    inference_s: float
    cached: CachedOracle
    refuted: bool
    verify_calls: int
    verify_time_s: float


def _extract(nlp, method: str, scorer, seed: int, restarts: int,
             verify_restarts: int = VERIFY_RESTARTS, staged: bool = EXTRACTION_STAGED) -> _Extraction:
    """One conflict of ``nlp`` with ``method`` (:class:`_Extraction`); with no conflict the
    cache's verdict on the whole NLP holds a witness.

    ``refuted``: the guard refuted even the conflict of its last repair (the 3-restart oracle kept
    calling feasible subgraphs infeasible, a sign that the candidate may be feasible after all).
    The whole NLP is then solved once from that conflict's witness: a solution makes it feasible
    (no conflict); otherwise the conflict is None and nothing may be stored -- the candidate is
    dropped as its own solve said, its extensions stay."""
    t0 = time.perf_counter()
    scores = scorer(nlp) if method in GNN_METHODS else None
    t_inf = time.perf_counter() - t0
    cached = CachedOracle(SolverOracle(nlp, restarts=restarts, seed=seed, staged=staged))
    inner = make_algorithm(PLANNER_METHODS[method], nlp, cached, scores=scores)
    alg = NeighbourGuard(inner, nlp, seed, verify_restarts=verify_restarts)
    conflict = alg.compute(nlp.variable_names)
    relaxed = 0
    for e in (inner, getattr(inner, "reducer", None)):
        if isinstance(e, Expert):
            relaxed += sum((s for s in e.relaxed_stats.values()), Stats()).calls
    calls, refuted = int(alg.stats.calls + relaxed), bool(alg.refuted)
    if conflict is not None and refuted:
        conflict = None
        w = solve_from_witness(nlp, cached, nlp.variable_names, alg.refuted_witness, seed)
        calls += 1
        if w is not None:
            cached.record_feasible(nlp.variable_names, w)
            refuted = False
    return _Extraction(conflict, calls, time.perf_counter() - t0, t_inf, cached, refuted,
                       alg.verify_calls, alg.verify_time_s)


def plan(scene: Scene, goal: Goal, method: str = "gnn+e", run: Path | str | None = None, *,
         max_length: int = DEFAULT_MAX_LENGTH, time_budget_s: float | None = None, seed: int = 0,
         restarts: int = DEFAULT_RESTARTS, verify_restarts: int = VERIFY_RESTARTS, scorer: Callable | None = None,
         progress: Callable[[PlanResult], None] | None = None, pybullet: bool = True,
         grasp_modes: Sequence[str] = TOP_ONLY, extraction_restarts: int | None = EXTRACTION_RESTARTS,
         extraction_staged: bool = EXTRACTION_STAGED) -> PlanResult:
    """Plan for ``goal`` in ``scene`` (module docstring).

    ``method``: a key of :data:`PLANNER_METHODS`; the GNN methods need ``run`` (a training run
    directory) or a ready ``scorer`` (``nlp -> p_feasible per variable``).  Stops with the first
    feasible candidate (``status="plan"``), when every candidate up to ``max_length`` is refuted
    (``"no-plan"``) or after ``time_budget_s`` (``"budget"``, checked before every expansion of
    the search and every candidate; a running extraction is not interrupted).
    ``progress(result)`` is called after each candidate.  ``grasp_modes``: the modes each pick and
    handover is tried with, in order (:mod:`fnlp_bench.plan.search`; default ``top`` only).
    ``verify_restarts``: fresh starts each conflict must resist before it is stored
    (:data:`VERIFY_RESTARTS`; 0 = only the neighbour-witness guard).  ``restarts``: the candidate
    solve's; ``extraction_restarts``, ``extraction_staged``: the restarts and staged start of
    conflict extraction's questions (:data:`EXTRACTION_RESTARTS`, None = ``restarts``;
    :data:`EXTRACTION_STAGED`).  :data:`PLANNER_OPTIONS` names the settings a table may vary.
    """
    limit_blas_threads()
    if extraction_restarts is not None and int(extraction_restarts) < 1:
        raise UserError(f"extraction_restarts must be >= 1, got {extraction_restarts}")
    ex_restarts = int(restarts if extraction_restarts is None else extraction_restarts)
    method = planner_method(method)
    if method in GNN_METHODS and scorer is None:
        if run is None:
            raise UserError(f"method {method} needs a trained GNN run; pass --run RUN_DIR")
        from fnlp_bench.plan.scoring import GNNScorer  # lazy: loads torch

        scorer = GNNScorer(run)
    if int(max_length) < 0:
        raise UserError(f"max_length must be >= 0, got {max_length}")
    t_start = time.perf_counter()
    grasp_modes = check_grasp_modes(grasp_modes)
    res = PlanResult("no-plan", method, str(goal), int(max_length), grasp_modes=grasp_modes)
    db = ConflictDB()
    pruner = _Pruner(scene, db, res)
    over = None if time_budget_s is None else (lambda: time.perf_counter() - t_start > time_budget_s)
    search = CandidateSearch(scene, goal, max_length, prune=pruner, stop=over, grasp_modes=grasp_modes)

    def sync() -> None:
        st = search.stats
        res.candidates_generated, res.candidates_pruned = st.candidates, st.pruned_candidates
        res.prefixes_pruned, res.nodes = st.pruned_prefixes, st.nodes
        res.exhausted_lengths = list(st.exhausted_lengths)
        res.total_time_s = time.perf_counter() - t_start

    for cand in search.candidates():
        if over is not None and over():
            res.status = "budget"
            break
        nlp = build_nlp(scene, cand)
        r = solve(nlp, restarts=restarts, seed=seed)
        res.candidates_solved += 1
        res.candidate_solve_time_s += r.solve_time_s
        witness = r.witness if r.feasible else None
        conflict = None
        if witness is None:
            ex = _extract(nlp, method, scorer, seed, ex_restarts, verify_restarts, bool(extraction_staged))
            conflict = ex.conflict
            res.extractions += 1
            res.extraction_nlps += ex.calls
            res.extraction_time_s += ex.wall_s
            res.inference_time_s += ex.inference_s
            res.verification_nlps += ex.verify_calls
            res.verification_time_s += ex.verify_time_s
            if ex.refuted:  # no conflict survived the guard: the candidate is dropped, nothing learned
                res.conflicts_refuted += 1
            elif conflict is None:  # extraction solved the whole NLP after all (a first-solve miss)
                res.extractions_without_conflict += 1
                witness = ex.cached.verdict(nlp.variable_names).witness
        if witness is not None:
            rep = check_witness(nlp, dict(witness)) if pybullet else None
            if rep is None or rep.ok:
                res.status, res.plan, res.witness = "plan", cand, dict(witness)
                res.check = None if rep is None else rep.summary()
                break
            # a witness PyBullet rejects is no plan; nothing is learned from it
            res.conflicts.append({"source": [str(a) for a in cand], "pybullet_rejected": rep.summary()})
            sync()
            continue
        if conflict is not None:
            pat = pattern_of(nlp, conflict, source=" ; ".join(str(a) for a in cand))
            k = db.shortest_prefix(nlp, pat)
            new = db.add(pat)
            res.conflicts.append({"source": [str(a) for a in cand], "size": pat.size, "keyframes": pat.n_labels,
                                  "prefix_length": k, "new": new,
                                  "variables": sorted(conflict, key=nlp._index.__getitem__)})
            if k == 0:  # the start itself is infeasible: every candidate contains the conflict
                sync()
                res.status = "no-plan"
                res.exhausted_lengths = list(range(res.max_length + 1))
                if progress is not None:
                    progress(res)
                return res
            search.cut(int(k))
        sync()
        if progress is not None:
            progress(res)
    sync()
    if res.status == "no-plan" and (search.stats.stopped or not res.exhausted_lengths
                                    or res.exhausted_lengths[-1] != res.max_length):
        res.status = "budget"  # the search stopped on the budget between candidates
    return res


def stored_conflicts(result: PlanResult) -> list[tuple[tuple[str, ...], tuple[str, ...]]]:
    """The conflicts ``result`` stored, as ``(candidate actions, conflict variables)`` (for
    :func:`recheck_conflicts`)."""
    return [(tuple(c["source"]), tuple(c["variables"])) for c in result.conflicts if "variables" in c]


def _evenly(samples, n: int) -> list:
    """At most ``n`` of the distinct ``samples`` (first-seen order), evenly spread over them."""
    samples = list(dict.fromkeys(samples))
    if not samples:
        return []
    pick = np.unique(np.linspace(0, len(samples) - 1, min(n, len(samples))).round().astype(int))
    return [samples[i] for i in pick]


def recheck_conflicts(scene: Scene, samples, n: int = 50, seed: int = 0, restarts: int = RECHECK_RESTARTS) -> dict:
    """Solve ``n`` stored conflicts (evenly spread over ``samples``, :func:`stored_conflicts`) again,
    each ``G[M]`` in its candidate's NLP from ``restarts`` fresh random starts (no staged start,
    seeds offset by :data:`RECHECK_SEED_OFFSET`): a solution refutes the conflict, a false one the
    database stored although it passed the planner's check.  Returns ``{"checked", "infeasible",
    "feasible": [[actions, variables] of those that solved]}``."""
    pick = _evenly(((tuple(a), tuple(v)) for a, v in samples), n)
    bad = []
    for acts, names in pick:
        nlp = build_nlp(scene, parse_actions("\n".join(acts), scene))
        order = sorted(names, key=nlp._index.__getitem__)
        r = solve(nlp, order, restarts=int(restarts), seed=seed + RECHECK_SEED_OFFSET, staged=False)
        if r.feasible:
            bad.append([list(acts), list(order)])
    return {"checked": int(len(pick)), "infeasible": int(len(pick) - len(bad)), "feasible": bad}


def verify_pruned(scene: Scene, samples, n: int = 50, seed: int = 0, restarts: int = PRUNED_CHECK_RESTARTS) -> dict:
    """Solve ``n`` pruned prefixes (evenly spread over ``samples``) from ``restarts`` starts each
    (:data:`PRUNED_CHECK_RESTARTS`, more than a conflict must resist): each must be infeasible.

    A pruned prefix's NLP is a subgraph of every extension's NLP, so its infeasibility is the
    stronger claim.  Returns ``{"checked", "infeasible", "feasible": [prefixes that solved]}``."""
    pick = _evenly((tuple(s) for s in samples), n)
    bad = []
    for pre in pick:
        r = solve(build_nlp(scene, parse_actions("\n".join(pre), scene)), restarts=restarts, seed=seed)
        if r.feasible:
            bad.append(list(pre))
    return {"checked": int(len(pick)), "infeasible": int(len(pick) - len(bad)), "feasible": bad}

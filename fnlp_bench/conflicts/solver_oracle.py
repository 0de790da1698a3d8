"""The Factored-NLP feasibility oracle: :class:`SolverOracle` plugs :func:`fnlp_bench.solve.solve`
into the generic algorithms.

Elements of the oracle are *variable names* of a :class:`~fnlp_bench.nlp.FactoredNLP`; a subset
``X'`` stands for the variable-induced subgraph ``G[X']`` (the variables and every constraint whose
variables all lie in ``X'``).  :class:`SolverOracle` answers with :func:`~fnlp_bench.solve.solve`:
feasible with a witness (a value for every variable of ``X'``), or infeasible (a sound
certificate, e.g. a reach bound, or "no restart converged").  ``witness_satisfies`` lets the
cache answer a new subgraph with an old witness: the witness must hold every variable of the new
subgraph and violate none of its constraints by more than ``10 * FEASIBILITY_TOL`` -- the same
acceptance test ``solve`` applies to its own witnesses, so a witness hit is exactly as
trustworthy as a solve.  :func:`variable_key` (the NLP's variable order: keyframe by keyframe,
robots, then per object ``A`` and ``a``) and :func:`keyframe_of` bind the algorithms' canonical
order and time index to an NLP.

CAVEAT
    The algorithms assume a monotone oracle.  A witness is a proof of feasibility; an
    infeasible verdict is a proof only when ``solve`` certifies it (reach bound, empty
    domain, violated constant row) and otherwise means "no restart converged", which can be
    a false negative.  Certification guards the minimality side (witnesses); the
    infeasibility side is as good as the solver's infeasible verdicts.
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping

import numpy as np

from fnlp_bench.conflicts.oracle import Verdict
from fnlp_bench.nlp import FactoredNLP
from fnlp_bench.solve import DEFAULT_RESTARTS, FEASIBILITY_TOL, solve

__all__ = ["SolverOracle", "variable_key", "keyframe_of"]


class SolverOracle:
    """Feasibility of variable-induced subgraphs ``G[subset]`` of ``nlp`` by :func:`solve` (an
    :class:`~fnlp_bench.conflicts.oracle.Oracle`).

    ``oracle(subset, warm_start=None) -> Verdict``: ``witness`` is solve's witness (dict
    variable name -> value) when feasible, ``solve_time_s`` solve's time.  ``exclude_types``
    drops whole constraint types (e.g. ``{"Collision"}``: a relaxed oracle whose infeasible
    verdicts imply those of the full one).  ``staged``: solve's staged second start (default on;
    the planner's ``EXTRACTION_STAGED`` can turn it off, docs/planning.md).  Counters: ``calls``, ``calls_feasible``,
    ``calls_infeasible``, ``solver_time_s``.
    """

    supports_warm_start = True

    def __init__(
        self,
        nlp: FactoredNLP,
        *,
        restarts: int = DEFAULT_RESTARTS,
        seed: int = 0,
        exclude_types: Iterable[str] = (),
        staged: bool = True,
    ) -> None:
        self.nlp = nlp
        self.staged = bool(staged)
        self.restarts = int(restarts)
        self.seed = int(seed)
        self.exclude_types = frozenset(exclude_types)
        self.calls_feasible = 0
        self.calls_infeasible = 0
        self.solver_time_s = 0.0
        self.last_result = None  # the SolveResult of the latest call

    @property
    def calls(self) -> int:
        return self.calls_feasible + self.calls_infeasible

    def relaxed(self, exclude_types: Iterable[str]) -> SolverOracle:
        """A new oracle on the same NLP and options with ``exclude_types`` added."""
        return SolverOracle(self.nlp, restarts=self.restarts, seed=self.seed,
                            exclude_types=self.exclude_types | frozenset(exclude_types), staged=self.staged)

    def __call__(self, subset: Iterable[str], warm_start: Mapping[str, np.ndarray] | None = None) -> Verdict:
        names = sorted(set(subset), key=self.nlp._index.__getitem__)
        kw = dict(restarts=self.restarts, seed=self.seed, warm_start=dict(warm_start) if warm_start else None,
                  exclude_types=self.exclude_types, staged=self.staged)
        res = solve(self.nlp, names, **kw)
        self.last_result = res
        self.solver_time_s += res.solve_time_s
        if res.feasible:
            self.calls_feasible += 1
            return Verdict(True, res.witness, res.solve_time_s)
        self.calls_infeasible += 1
        return Verdict(False, None, res.solve_time_s)

    def witness_satisfies(self, witness: Any, subset: Iterable[str]) -> bool:
        """True iff ``witness`` has every variable of ``subset`` and satisfies ``G[subset]``
        (minus ``exclude_types``) to ``10 * FEASIBILITY_TOL`` -- solve's own acceptance test."""
        if not isinstance(witness, Mapping):
            return False
        s = list(subset)
        if any(n not in witness for n in s):
            return False
        return self.nlp.max_violation(witness, s, exclude_types=self.exclude_types) <= 10 * FEASIBILITY_TOL


def variable_key(nlp: FactoredNLP):
    """The canonical element order of ``nlp``: its variable order (a ``key`` for the algorithms)."""
    index = {n: i for i, n in enumerate(nlp.variable_names)}
    return index.__getitem__


def keyframe_of(nlp: FactoredNLP):
    """``time_of`` of ``nlp`` for :class:`~fnlp_bench.conflicts.expert.Expert`: a variable's keyframe index."""
    return lambda name: nlp.variable(name).t

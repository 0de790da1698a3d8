"""Feasibility of a variable-induced subgraph with SciPy's SLSQP on a reduced problem: :func:`solve`.

``solve(nlp, subset)`` decides whether ``G[subset]`` (the variables ``subset`` and every
constraint whose variables all lie in it) is feasible.

Reduction (``../shared/DESIGN.md`` §2, :mod:`fnlp_bench.solve.reduce`): SLSQP only sees the free degrees of freedom.

1. Box-shaped unary constraints become bounds: ``Ref`` fixes a variable (a relative pose at its
   start value, ``q[r,0]`` at home), ``Grasp`` and ``Pos`` bound components (``Pos`` fixes the
   height).  Joint limits bound every ``q``.
2. ``Equal`` chains present in the subgraph are merged into one variable (union-find), with the
   intersection of their members' bounds.
3. ``PoseDiff(A, a, parent)`` present in the subgraph *defines* ``A = parent ∘ a`` (a forest: each
   ``A`` has one PoseDiff; supports form no cycles), so ``A`` is substituted; for a gripper parent
   the two rows "grasp axis vertical" and the row "pointing down" stay as constraints.
4. Every other constraint (``Kin``, ``Collision``) stays a constraint.  Rows that depend on no free
   variable are evaluated once: violated ⇒ infeasible, satisfied ⇒ dropped.

Verdict: feasible iff some restart reaches ``max violation <= tol`` (``FEASIBILITY_TOL``) of the
*reduced* rows and bounds; the witness is then mapped back to every original variable of the
subgraph and checked against every original constraint (``nlp.max_violation``).  A restart is
abandoned early when the violation stalls (not down by 10 % over ``STALL_WINDOW`` iterations).
Restarts: 0 = the NLP's initial values ``x0`` (or a given warm start); 1 = *staged*: the time prefixes
``t <= T`` of the subgraph are solved in turn (each with the full restart budget, unstaged),
each warm-started from the previous one's witness, and the joint problem starts from the result;
a prefix judged infeasible ends the solve with an infeasible verdict (monotonicity); when the
subgraph spans one keyframe restart 1 is ``x0`` with joint noise σ = 0.3 rad and random relative
poses within their bounds.  2, 3 = ``x0`` with joint noise σ = 0.6 rad and random relative poses;
≥ 4 = random joint angles within limits.  Before solving, sound necessary conditions (reach bounds) may certify infeasibility.

Cost: SLSQP's subproblem is dense, (rows x free scalars), about 18 x 18 per action, so one iteration
costs O(length^3); this, not the reduction, is what bounds sequences to ``core.limits.MAX_ACTIONS``
and the problem to ``core.limits.MAX_SOLVER_CELLS`` (free scalars x rows; a one-line UserError
before SLSQP runs; measurements in ``docs/scene.md``, "Workspace").
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Iterable

import numpy as np
from scipy.optimize import minimize

from fnlp_bench.core.limits import check_solver_size
from fnlp_bench.nlp import FactoredNLP
from fnlp_bench.solve.certificates import constant_rows_violation, reach_certificate
from fnlp_bench.solve.rows import ReducedProblem

FEASIBILITY_TOL = 1e-5  #: max violation (m, rad) of any constraint row for a feasible verdict
DEFAULT_RESTARTS = 3
MAX_ITER = 150
STALL_WINDOW = 8
STALL_RATIO = 0.9
REGULARISER = 1e-6  #: weight of 0.5 * ||x - x0||^2
SLSQP_ACC = 1e-10


def limit_blas_threads() -> None:
    """One BLAS thread per process: SLSQP's small dense solves are 5-10x slower with more."""
    global _BLAS_LIMITED
    if not _BLAS_LIMITED:
        from threadpoolctl import threadpool_limits  # lazy: only solver processes need it

        threadpool_limits(1, user_api="blas")
        _BLAS_LIMITED = True


_BLAS_LIMITED = False


@dataclass
class SolveResult:
    """Outcome of :func:`solve` (times in seconds, violations in m / rad).

    ``n_variables``: variables of the subgraph; ``n_free_scalars``: scalar components left free
    after the reduction (SLSQP's dimension); ``n_rows``: its equality and inequality rows.
    """

    feasible: bool
    witness: dict[str, np.ndarray] | None
    max_violation: float
    iterations: int
    restarts: int
    solve_time_s: float
    n_variables: int
    n_constraints: int
    n_free_scalars: int
    n_rows: int
    certificate: str | None = None
    status: str = ""

    def summary(self) -> dict:
        return {
            "feasible": self.feasible,
            "max_violation": self.max_violation,
            "iterations": self.iterations,
            "restarts": self.restarts,
            "solve_time_s": self.solve_time_s,
            "n_variables": self.n_variables,
            "n_constraints": self.n_constraints,
            "n_free_scalars": self.n_free_scalars,
            "n_rows": self.n_rows,
            "certificate": self.certificate,
            "status": self.status,
        }


class _Stop(Exception):
    pass



def _restart_x0(rp: ReducedProblem, k: int, base_values: dict[str, np.ndarray], rng: np.random.Generator) -> np.ndarray:
    x = rp.x_from_values(base_values)
    if k == 0:
        return x
    lo = np.where(np.isfinite(rp.lower), rp.lower, x - 0.1)
    hi = np.where(np.isfinite(rp.upper), rp.upper, x + 0.1)
    is_q = np.zeros(rp.n_free, dtype=bool)
    for name in rp.subset:
        m = rp.maps[name]
        if m.kind == "q":
            is_q[m.idx[m.idx >= 0]] = True
    if k in (1, 2, 3):
        # perturbed seeds: joint noise (0.3 rad, then 0.6 rad), relative poses uniform in bounds
        x = x.copy()
        x[is_q] += rng.normal(0.0, 0.3 if k == 1 else 0.6, size=int(is_q.sum()))
        x[~is_q] = rng.uniform(lo[~is_q], hi[~is_q])
    else:
        x = x.copy()
        x[is_q] = rng.uniform(lo[is_q], hi[is_q])
        x[~is_q] = rng.uniform(lo[~is_q], hi[~is_q])
    return rp.clip(x)


def solve(nlp: FactoredNLP, subset: Iterable[str] | None = None, *, restarts: int = DEFAULT_RESTARTS,
          tol: float = FEASIBILITY_TOL, seed: int = 0, warm_start: dict[str, np.ndarray] | None = None,
          max_iter: int = MAX_ITER, certify: bool = True, exclude_types: Iterable[str] = (),
          staged: bool = True) -> SolveResult:
    """Decide feasibility of ``G[subset]`` (the whole NLP when ``subset`` is None).

    ``exclude_types`` drops whole constraint types (e.g. ``{"Collision"}``) — a relaxation used by
    the expert heuristic; the witness is then checked against the remaining constraints only.
    """
    limit_blas_threads()
    t0 = time.perf_counter()
    names = nlp.variable_names if subset is None else list(subset)
    ex = frozenset(exclude_types)
    rp = ReducedProblem(nlp, names, ex)
    n_cons = len(rp.constraints)

    def result(feasible, witness, viol, iters, nrest, cert=None, status=""):
        return SolveResult(feasible, witness, float(viol), iters, nrest, time.perf_counter() - t0, len(names),
                           n_cons, rp.n_free, rp.n_eq + rp.n_in, cert, status)

    if rp.infeasible_reason:
        return result(False, None, np.inf, 0, 0, rp.infeasible_reason, "certified")
    reason = constant_rows_violation(rp, tol)
    if reason:
        return result(False, None, np.inf, 0, 0, reason, "certified")
    if certify:
        reason = reach_certificate(rp)
        if reason:
            return result(False, None, np.inf, 0, 0, reason, "certified")

    check_solver_size(rp.n_free, rp.n_eq + rp.n_in)  # after the certificates, which need no SLSQP
    base_values = dict(nlp.x0)
    if warm_start:
        base_values.update(warm_start)
    rng = np.random.default_rng(seed)
    total_iters = 0
    best_v = np.inf
    times = sorted({nlp.variable(n).t for n in names})
    for k in range(max(1, restarts)):
        if k == 1 and staged and len(times) > 1:
            # staged restart: solve growing time prefixes, each warm-started from the last; a
            # prefix judged infeasible (with the full restart budget) proves the whole subgraph
            # infeasible by monotonicity, at the same level of trust as any infeasible verdict
            values, iters, bad = _staged_values(nlp, names, times, base_values, tol, ex, seed, restarts, max_iter)
            total_iters += iters
            if bad is not None:
                return result(False, None, best_v, total_iters, k + 1, None, f"infeasible time prefix t<={bad}")
            x0 = rp.x_from_values(values)
        else:
            x0 = _restart_x0(rp, k, base_values, rng)
        x, v, iters = _slsqp(rp, x0, tol, max_iter)
        total_iters += iters
        best_v = min(best_v, v)
        if v <= tol:
            witness = _witness(rp, x)
            full_v = nlp.max_violation(witness, names, exclude_types=ex, constraints=rp.constraints)
            if full_v <= 10 * tol:
                return result(True, witness, full_v, total_iters, k + 1, None, "solved")
            best_v = min(best_v, full_v)
    return result(False, None, best_v, total_iters, max(1, restarts), None, "not solved")


def _staged_values(nlp: FactoredNLP, names: list[str], times: list[int], base_values: dict, tol: float,
                   exclude: frozenset, seed: int, restarts: int, max_iter: int
                   ) -> tuple[dict[str, np.ndarray], int, int | None]:
    """Initial values from solving the time prefixes ``t <= T`` of the subgraph in turn.

    Each prefix is warm-started from the previous prefix's witness (and the seeds for the new
    keyframe) and solved with the full restart budget (without staging).  Returns the values, the
    iterations spent, and the first ``T`` whose prefix is infeasible (None if all solved).
    """
    values = dict(base_values)
    iters = 0
    for T in times[:-1]:
        sub = [n for n in names if nlp.variable(n).t <= T]
        r = solve(nlp, sub, restarts=restarts, tol=tol, seed=seed + T, warm_start=values, certify=True,
                  exclude_types=exclude, staged=False, max_iter=max_iter)
        iters += r.iterations
        if not r.feasible:
            return values, iters, T
        values.update(r.witness)
    return values, iters, None


def _witness(rp: ReducedProblem, x: np.ndarray) -> dict[str, np.ndarray]:
    vals, _, _ = rp.values(x, with_jac=False)
    return {k: v.copy() for k, v in vals.items()}


def _slsqp(rp: ReducedProblem, x0: np.ndarray, tol: float, max_iter: int) -> tuple[np.ndarray, float, int]:
    """One SLSQP run; returns (best x, its max violation, iterations)."""
    if rp.n_free == 0:
        return x0, rp.violation(x0), 0
    xr = x0.copy()
    w = REGULARISER
    hist: list[float] = []
    best = {"x": x0.copy(), "v": rp.violation(x0)}
    if best["v"] <= tol:
        return best["x"], best["v"], 0

    def cb(xk):
        v = rp.violation(xk)
        hist.append(v)
        if v < best["v"]:
            best["x"], best["v"] = xk.copy(), v
        if v <= tol:
            raise _Stop
        if len(hist) > STALL_WINDOW and v > STALL_RATIO * hist[-1 - STALL_WINDOW]:
            raise _Stop

    cons = []
    if rp.n_eq:
        cons.append({"type": "eq", "fun": lambda x: rp.evaluate(x)[0], "jac": lambda x: rp.evaluate(x)[1]})
    if rp.n_in:
        cons.append({"type": "ineq", "fun": lambda x: -rp.evaluate(x)[2], "jac": lambda x: -rp.evaluate(x)[3]})
    bounds = [(lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None) for lo, hi in zip(rp.lower, rp.upper)]
    try:
        res = minimize(lambda x: 0.5 * w * float(np.sum((x - xr) ** 2)), x0, jac=lambda x: w * (x - xr),
                       method="SLSQP", bounds=bounds, constraints=cons, callback=cb,
                       options={"maxiter": max_iter, "ftol": SLSQP_ACC})
        v = rp.violation(res.x)
        if v < best["v"]:
            best["x"], best["v"] = res.x.copy(), v
    except _Stop:
        pass
    return best["x"], best["v"], len(hist)

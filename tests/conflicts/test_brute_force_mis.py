"""MARCO's complete MIS enumeration (fnlp_bench.conflicts.enumerate_mis) against brute force on a
small real NLP: all 2^12 variable subsets of a pick/place NLP with two overlapping reach conflicts
are decided by the solver, and the MIS are read off the definition (infeasible, every
one-smaller subset feasible)."""

from __future__ import annotations

import itertools
import math

import pytest

from fnlp_bench.conflicts import CachedOracle, SolverOracle, certify_mis, enumerate_mis
from fnlp_bench.core.actions import Action
from fnlp_bench.core.scene import Object, Robot, Scene, Table
from fnlp_bench.nlp import build_nlp

TABLE = Table("table", 0.0, 0.0, 0.0, (2.3, 1.24, 0.1), 0.6)
ROBOTS = (Robot("r0", -0.4, -0.3, 0.6, math.pi / 2), Robot("r1", 0.4, -0.3, 0.6, math.pi / 2))
FAR_PAD = Table("pad0", 0.95, 0.3, 0.0, (0.2, 0.2, 0.04), 0.64)  # 1.4 m from r0's base


def _nlp(block_xy):
    scene = Scene((TABLE, FAR_PAD), ROBOTS, (Object("b0", "block", (0.06, 0.15, 0.09), "table", (*block_xy, 0.0)),))
    scene.validate()
    return build_nlp(scene, [Action("pick", "r0", "b0"), Action("place", "r0", "b0", "pad0")])


def brute_force_mis(nlp) -> set[frozenset]:
    """Every subset decided (largest first, so a feasible superset's verdict covers its subsets:
    a witness of G[S] restricted to T ⊂ S is a witness of G[T]); no MARCO, no shrinking."""
    oracle = CachedOracle(SolverOracle(nlp), witness_check=False, warm_start=False)
    names = nlp.variable_names
    feasible = {frozenset(): True}
    for k in range(len(names), 0, -1):
        for s in itertools.combinations(names, k):
            feasible[frozenset(s)] = oracle.verdict(frozenset(s)).feasible
    return {s for s, f in feasible.items() if not f and all(feasible[s - {x}] for x in s)}


@pytest.mark.parametrize("block_xy,n_mis", [pytest.param((-0.4, 0.15), 1, marks=pytest.mark.slow),
                                            ((-1.05, 0.54), 2)])
def test_marco_finds_exactly_the_brute_force_mis(block_xy, n_mis):
    """Block reachable (only the place on the far pad conflicts) or in the far corner (the pick
    conflicts too: two MIS sharing a[b0,1])."""
    nlp = _nlp(block_xy)
    assert len(nlp.variable_names) == 12
    brute = brute_force_mis(nlp)
    assert len(brute) == n_mis
    res = enumerate_mis(CachedOracle(SolverOracle(nlp)), nlp.variable_names, max_mis=None)
    assert res.complete and not res.budget_hit
    assert set(res.mis) == brute
    assert frozenset({"a[b0,1]", "a[b0,2]", "q[r0,2]"}) in brute  # the place: Kin/place + pad bounds
    # MARCO's maximal feasible sets are feasible and maximal among the brute-force verdicts
    o = CachedOracle(SolverOracle(nlp), cache=False, witness_check=False, warm_start=False)
    for f in res.mss:
        assert not any(m <= f for m in brute)
        assert all(any(m <= f | {x} for m in brute) for x in set(nlp.variable_names) - f)
    for m in brute:
        assert certify_mis(o, m, require_witness=True, fresh=True)

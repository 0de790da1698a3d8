"""Tests for the NLP side of fnlp_bench.conflicts: the solver oracle, the extraction methods on real NLPs,
the guard and the labels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fnlp_bench.conflicts import (
    METHODS,
    CachedOracle,
    SolverOracle,
    certify_mis,
    extract,
    label_nlp,
    make_algorithm,
)
from fnlp_bench.core.actions import Action
from fnlp_bench.core.sampling import instance
from fnlp_bench.core.scene import Object, Robot, Scene, Table
from fnlp_bench.errors import UserError
from fnlp_bench.nlp import build_nlp
from fnlp_bench.solve import solve

#: Small infeasible Train instances (5 actions) with one 5-variable MIS each (labelling a few seconds).
INFEASIBLE_SEEDS = (9, 11)
#: A feasible one (4 actions).
FEASIBLE_SEED = 2


def train_instance(i: int):
    """The Train-size random instance of seed ``i`` (the instances of ``bench extract``)."""
    return build_nlp(*instance(np.random.default_rng(i)))


@pytest.fixture(scope="module")
def instances():
    return {i: train_instance(i) for i in (*INFEASIBLE_SEEDS, FEASIBLE_SEED)}


@pytest.fixture(scope="module")
def labels(instances):
    return {i: label_nlp(instances[i]) for i in INFEASIBLE_SEEDS}


def out_of_reach_nlp():
    """One robot at the left end of the table, one block at the far right end (≈1.8 m away,
    the Panda reaches < 0.9 m): ``pick r0 b0; place r0 b0 table``."""
    table = Table("table", 0.0, 0.0, 0.0, (2.3, 1.24, 0.1), 0.6)
    robot = Robot("r0", -0.8, -0.3, 0.6, math.pi / 2)
    block = Object("b0", "block", (0.06, 0.15, 0.09), "table", (0.9, 0.4, 0.0))
    scene = Scene((table,), (robot,), (block,))
    acts = [Action("pick", "r0", "b0"), Action("place", "r0", "b0", "table")]
    return build_nlp(scene, acts)


# ----------------------------------------------------------------------------------------------
# The oracle
# ----------------------------------------------------------------------------------------------


def test_oracle_counts_and_verdicts(instances):
    nlp = instances[FEASIBLE_SEED]
    o = SolverOracle(nlp)
    v = o(nlp.variable_names)
    assert v.feasible and set(v.witness) == set(nlp.variable_names) and v.solve_time_s > 0
    assert o.calls == 1 and o.calls_feasible == 1 and o.solver_time_s == pytest.approx(v.solve_time_s)
    assert SolverOracle.supports_warm_start
    # warm start from its own witness: solved at once
    v2 = o(nlp.variable_names, warm_start=v.witness)
    assert v2.feasible and o.calls == 2


def test_subsets_without_robot_and_relaxed_oracle_work(instances):
    # solve.py raises on subgraphs without robot sphere rows; the oracle works around it
    nlp = instances[9]
    o = SolverOracle(nlp)
    no_q = [n for n in nlp.variable_names if nlp.variable(n).kind != "q"]
    assert o(no_q).feasible
    relaxed = o.relaxed({"Collision"})
    assert relaxed.exclude_types == frozenset({"Collision"})
    assert relaxed(["q[r1,1]"]).feasible


def test_witness_satisfies_agrees_with_solve(instances, labels):
    rng = np.random.default_rng(0)
    nlp = instances[FEASIBLE_SEED]
    o = SolverOracle(nlp)
    names = nlp.variable_names
    full = o(names)
    assert full.feasible
    for _ in range(6):
        k = int(rng.integers(3, len(names)))
        s = [str(x) for x in rng.choice(names, size=k, replace=False)]
        direct = solve(nlp, s)
        # a witness of the whole NLP satisfies every induced subgraph; so does solve's own
        assert direct.feasible and o.witness_satisfies(full.witness, s)
        assert o.witness_satisfies(direct.witness, s)
        # a witness lacking a variable never answers
        missing = next(n for n in names if n not in direct.witness)
        assert not o.witness_satisfies(direct.witness, s + [missing])
    # infeasible side: a witness of "all but one variable of a MIS" fails on the MIS
    nlp = instances[9]
    o = SolverOracle(nlp)
    mis = sorted(labels[9].mis[0], key=nlp._index.__getitem__)
    last = mis[-1]
    assert not solve(nlp, mis).feasible
    rest = [n for n in nlp.variable_names if n != last]
    w = o(rest)
    assert w.feasible
    w2 = o([last], warm_start=None).witness
    merged = {**w.witness, **w2}  # holds every MIS variable, but cannot satisfy the MIS
    assert not o.witness_satisfies(merged, mis)
    assert o.witness_satisfies(merged, mis[:-1]) and o.witness_satisfies(merged, [last])
    assert not o.witness_satisfies(None, mis[:1]) and not o.witness_satisfies({}, mis[:1])


# ----------------------------------------------------------------------------------------------
# Algorithms
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", INFEASIBLE_SEEDS)
@pytest.mark.parametrize("method", ["deletion", "quickxplain", "expert"])
def test_single_mis_methods_certified(instances, labels, seed, method):
    nlp = instances[seed]
    cached = CachedOracle(SolverOracle(nlp))
    alg = make_algorithm(method, nlp, cached)
    m = alg.compute(nlp.variable_names)
    assert m is not None and m
    assert certify_mis(cached, m, fresh=True)
    assert certify_mis(cached, m, require_witness=True)
    # independent re-solve: more restarts, another seed -- still infeasible
    assert not solve(nlp, sorted(m), restarts=8, seed=12345).feasible
    # the labels were enumerated completely, so every MIS is among them
    lab = labels[seed]
    assert lab.complete and m in lab.mis
    assert alg.stats.calls >= 1


def test_oracle_and_model_methods(instances, labels):
    nlp = instances[11]
    true_mis = labels[11].mis[0]
    cached = CachedOracle(SolverOracle(nlp))
    alg = make_algorithm("oracle", nlp, cached)
    assert alg.compute(nlp.variable_names, start=true_mis) == true_mis
    assert alg.used_start and alg.stats.calls <= len(true_mis) + 1
    scores = {n: (0.1 if n in true_mis else 0.9) for n in nlp.variable_names}
    for method in ("model+g1", "model+e", "gnn", "model+g1-paper"):
        cached = CachedOracle(SolverOracle(nlp))
        alg = make_algorithm(method, nlp, cached, scores=scores)
        assert alg.compute(nlp.variable_names) == true_mis
    # array scores in nlp.variables order work too
    arr = np.array([scores[n] for n in nlp.variable_names])
    alg = make_algorithm("model", nlp, CachedOracle(SolverOracle(nlp)), scores=arr)
    assert alg.compute(nlp.variable_names) == true_mis


def test_unknown_method_and_missing_scores(instances):
    nlp = instances[11]
    cached = CachedOracle(SolverOracle(nlp))
    with pytest.raises(UserError, match="did you mean 'quickxplain'"):
        make_algorithm("quickxplian", nlp, cached)
    with pytest.raises(UserError, match="scores"):
        make_algorithm("model+e", nlp, cached)
    with pytest.raises(UserError, match="did you mean 'enumerate'"):
        extract(nlp, "enumerat")
    assert set(METHODS) >= {"deletion", "quickxplain", "expert", "oracle", "model+g1", "model+e"}


# ----------------------------------------------------------------------------------------------
# Labels and extract
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", INFEASIBLE_SEEDS)
def test_labels_consistent(instances, labels, seed):
    nlp, lab = instances[seed], labels[seed]
    assert not lab.feasible and lab.mis and lab.complete and not lab.budget_hit
    assert all(lab.certified) and len(lab.certified) == len(lab.mis)
    members = set().union(*lab.mis)
    assert lab.y.shape == (len(nlp.variables),)
    assert [int(v) for v in lab.y] == [0 if n in members else 1 for n in nlp.variable_names]
    assert lab.stats.calls == lab.stats.calls_feasible + lab.stats.calls_infeasible > 0
    assert lab.stats.wall_time_s >= lab.stats.solver_time_s > 0
    for m in lab.mis:
        assert certify_mis(CachedOracle(SolverOracle(nlp)), m, fresh=True)
    d = lab.as_dict()
    assert d["mis"] == [sorted(m) for m in lab.mis] and len(d["y"]) == len(nlp.variables)


@pytest.mark.parametrize("seed", INFEASIBLE_SEEDS)
def test_one_search_restart_finds_the_same_certified_labels(instances, labels, seed):
    """quick-v7's labelling (one restart per enumeration question) on the instances above: the
    same MIS and labels as the default (two), each MIS still certified with fresh full-restart
    solves, with fewer infeasible-verdict restarts spent."""
    nlp, ref = instances[seed], labels[seed]
    lab = label_nlp(nlp, search_restarts=1)
    assert not lab.feasible and lab.complete and all(lab.certified)
    assert sorted(map(sorted, lab.mis)) == sorted(map(sorted, ref.mis))
    assert lab.y.tolist() == ref.y.tolist()
    for m in lab.mis:
        assert certify_mis(CachedOracle(SolverOracle(nlp)), m, fresh=True)
    assert lab.stats.solver_time_s > 0


def test_recheck_of_every_mis_drops_a_small_solver_miss(instances, labels, monkeypatch):
    """recheck_larger_than=0 (quick-v7): a small feasible set that reached the kept list (here
    injected into the enumeration's result, the neighbour check switched off) is re-solved with
    10x the restarts and a fresh seed and dropped; the default rechecks only MIS of more than
    LARGE_MIS variables and keeps it.  True MIS survive the recheck."""
    import dataclasses

    import fnlp_bench.conflicts.labels as L

    nlp = instances[11]
    true_mis = labels[11].mis[0]
    miss = frozenset(true_mis - {sorted(true_mis, key=nlp._index.__getitem__)[0]})
    assert len(miss) <= L.LARGE_MIS
    real = L.enumerate_mis

    def with_miss(*a, **k):
        res = real(*a, **k)
        return dataclasses.replace(res, mis=[*res.mis, miss])

    monkeypatch.setattr(L, "enumerate_mis", with_miss)
    monkeypatch.setattr(L, "refuted_by_neighbour_witness", lambda *a, **k: None)
    monkeypatch.setattr(L, "certify_mis", lambda *a, **k: True)
    kept = label_nlp(nlp, search_restarts=3)  # no re-solve at a lower standard either
    assert miss in kept.mis and kept.dropped_false_mis == 0
    lab = label_nlp(nlp, search_restarts=3, recheck_larger_than=0)
    assert miss not in lab.mis and lab.dropped_false_mis == 1 and not lab.complete
    assert sorted(map(sorted, lab.mis)) == sorted(map(sorted, labels[11].mis))


@pytest.mark.parametrize("seed", INFEASIBLE_SEEDS)
def test_windowed_shrink_finds_the_same_mis_as_plain_quickxplain(instances, labels, seed):
    """Labelling shrinks MARCO candidates with a time-window search + QuickXplain
    (``label_reducer``); on a complete enumeration it must give exactly the MIS that plain
    QuickXplain shrinking gives (both are exact shrinks of the same candidates)."""
    from fnlp_bench.conflicts import QuickXplain, enumerate_mis
    from fnlp_bench.conflicts.solver_oracle import variable_key

    nlp, lab = instances[seed], labels[seed]
    plain = enumerate_mis(CachedOracle(SolverOracle(nlp)), nlp.variable_names, max_mis=10, reduce=QuickXplain,
                          key=variable_key(nlp))
    assert plain.complete and lab.complete
    assert sorted(map(sorted, plain.mis)) == sorted(map(sorted, lab.mis))


def test_feasible_nlp_labels(instances):
    nlp = instances[FEASIBLE_SEED]
    lab = label_nlp(nlp)
    assert lab.feasible and lab.mis == [] and lab.certified == [] and lab.complete
    assert lab.y.dtype == np.int8 and np.all(lab.y == 1) and len(lab.y) == len(nlp.variables)
    r = extract(nlp, "quickxplain")
    assert r["feasible"] and r["conflicts"] == [] and r["certified"] == []


def test_budget_stops_enumeration(instances):
    lab = label_nlp(instances[11], budget_calls=3)
    assert lab.budget_hit and not lab.complete and lab.stopped_by == "budget_calls"


def test_out_of_reach_pick_has_the_derived_mis():
    """The pick at keyframe 1 is the only conflict.

    ``Kin/pick(a[b0,0], a[b0,1], q[r0,1])`` says: the block's start pose in the table frame
    (``a[b0,0]``, fixed by its ``Ref``) equals the gripper pose at keyframe 1 (FK of
    ``q[r0,1]``) composed with the in-hand relative pose ``a[b0,1]`` (bounded by ``Grasp``).
    The block is ≈1.8 m from the base, beyond any top grasp, so these three variables are
    infeasible together (solve certifies it by the reach bound).  Each proper subset lacks
    a variable of that Kin constraint, so only unary constraints (Ref, Grasp, joint
    limits, robot-table collision) remain, all satisfiable: the set is minimal.  Every
    other constraint is satisfiable without the pick (the place at keyframe 2 can put the
    block anywhere near the robot), so this is the *only* MIS.  ``A[b0,1]`` (the block's
    world pose) is not needed: it is defined by a PoseDiff and adds no restriction.
    """
    nlp = out_of_reach_nlp()
    expected = frozenset({"a[b0,0]", "a[b0,1]", "q[r0,1]"})
    r = solve(nlp, sorted(expected))
    assert not r.feasible and r.status == "certified" and "reach" in r.certificate
    for method in ("deletion", "quickxplain", "expert"):
        out = extract(nlp, method)
        assert out["conflicts"] == [sorted(expected, key=nlp.variable_names.index)], method
        assert out["certified"] == [True]
    lab = label_nlp(nlp)
    assert lab.mis == [expected] and lab.complete and lab.certified == [True]
    assert {n for n, y in zip(nlp.variable_names, lab.y) if y == 0} == expected
    e = extract(nlp, "enumerate")
    assert e["complete"] and not e["budget_hit"] and e["conflicts"] == [sorted(expected)]
    assert set(e["calls"]) >= {"feasible", "infeasible", "cache_hits", "total"}
    assert e["wall_time_s"] >= e["solver_time_s"] > 0


def test_extract_report_json_ready(instances):
    import json

    r = extract(instances[9], "expert")
    json.dumps(r)
    assert r["method"] == "expert" and r["found_by"] and r["certified"] == [True]
    assert r["calls"]["total"] >= r["calls"]["feasible"] + r["calls"]["infeasible"]
    r = extract(instances[9], "oracle")
    assert r["conflicts"] and r["certified"] == [True]


def test_neighbour_guard_repairs_a_solver_miss(instances, labels):
    from fnlp_bench.conflicts import DeletionFilter, NeighbourGuard

    nlp = instances[11]
    true_mis = labels[11].mis[0]
    v = sorted(true_mis, key=nlp._index.__getitem__)[0]
    miss = frozenset(true_mis - {v})  # feasible, but the inner method "found" it (a solver miss)

    class Wrong(DeletionFilter):
        calls = 0

        def compute(self, elements):
            Wrong.calls += 1
            if Wrong.calls == 1:
                return miss
            return super().compute(elements)

    cached = CachedOracle(SolverOracle(nlp))
    g = NeighbourGuard(Wrong(cached), nlp)
    assert g.compute(nlp.variable_names) in labels[11].mis
    assert g.repairs == 1 and g.stats.calls > 0
    assert cached.feasible(miss)  # recorded feasible: its witness is in the cache
    # a true MIS passes the guard untouched
    g = NeighbourGuard(make_algorithm("oracle", nlp, CachedOracle(SolverOracle(nlp))), nlp)
    assert g.compute(nlp.variable_names, start=true_mis) == true_mis and g.repairs == 0


def test_restart_check_refutes_a_false_conflict_the_neighbour_check_is_not_asked_about(instances, labels):
    """verify_restarts (the planner's guard): a feasible set returned by the inner method is refuted
    by fresh starts even with no neighbour check; after max_repairs the guard says so (refuted)
    instead of handing the false conflict on, and a true MIS passes untouched."""
    from fnlp_bench.conflicts import DeletionFilter, NeighbourGuard
    from fnlp_bench.conflicts.guard import refuted_by_restarts

    nlp = instances[11]
    true_mis = labels[11].mis[0]
    v = sorted(true_mis, key=nlp._index.__getitem__)[0]
    miss = frozenset(true_mis - {v})
    cached = CachedOracle(SolverOracle(nlp))
    before = cached.stats.calls
    assert refuted_by_restarts(nlp, cached, miss, 0, 3) is not None
    assert refuted_by_restarts(nlp, cached, frozenset(true_mis), 0, 3) is None
    assert cached.stats.calls == before + 2  # both solves are counted

    class AlwaysWrong(DeletionFilter):
        def compute(self, elements):
            return miss

    cached = CachedOracle(SolverOracle(nlp))
    g = NeighbourGuard(AlwaysWrong(cached), nlp, max_checks=0, max_repairs=1, verify_restarts=3)
    assert g.compute(nlp.variable_names) == miss
    assert g.refuted and g.refuted_witness is not None and g.repairs == 1
    assert cached.feasible(miss)
    # without verify_restarts and without neighbour checks the same false conflict goes through
    g = NeighbourGuard(AlwaysWrong(CachedOracle(SolverOracle(nlp))), nlp, max_checks=0, max_repairs=1)
    assert g.compute(nlp.variable_names) == miss and not g.refuted and g.repairs == 0
    g = NeighbourGuard(make_algorithm("oracle", nlp, CachedOracle(SolverOracle(nlp))), nlp, verify_restarts=3)
    assert g.compute(nlp.variable_names, start=true_mis) == true_mis and not g.refuted


def test_solver_oracle_passes_its_staged_option_on(instances, monkeypatch):
    """SolverOracle's ``staged`` option (the planner's EXTRACTION_STAGED) reaches solve, and the
    expert's relaxed oracles derived from the oracle keep it."""
    import fnlp_bench.conflicts.solver_oracle as so

    nlp = instances[11]
    seen = []
    real = so.solve

    def spy(*a, **kw):
        seen.append(kw.get("staged"))
        return real(*a, **kw)

    monkeypatch.setattr(so, "solve", spy)
    o = SolverOracle(nlp, staged=False)
    o(nlp.variable_names[:4])
    o.relaxed({"Collision"})(nlp.variable_names[:4])
    SolverOracle(nlp)(nlp.variable_names[:4])
    assert seen == [False, False, True]

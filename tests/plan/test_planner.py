"""The planner on crafted problems with known answers; soundness of what it pruned."""

import os

import numpy as np
import pytest

from fnlp_bench.core import parse_actions
from fnlp_bench.core.goals import parse_goal
from fnlp_bench.errors import UserError
from fnlp_bench.nlp import build_nlp
from fnlp_bench.plan import plan, recheck_conflicts, stored_conflicts, verify_pruned
from fnlp_bench.plan.crafted import crafted_problem
from fnlp_bench.solve import solve

#: a trained GNN run for the gnn methods of the slow tests (else a fixed stand-in scorer)
GNN_RUN = os.environ.get("FNLP_BENCH_GNN_RUN")


def _scorer():
    """The run's GNN, or fixed pseudo-random scores: the plan must not depend on the scores (every
    conflict is checked by the solver), only the cost of finding it does."""
    if GNN_RUN:
        from fnlp_bench.plan.scoring import GNNScorer

        return GNNScorer(GNN_RUN)

    def scores(nlp):
        return np.random.default_rng(len(nlp.variables)).uniform(size=len(nlp.variables))

    return scores


def test_handover_problem_admits_no_relay():
    """No support is reachable by both robots, so b0 can reach pad1 only by a handover in the air:
    r1 cannot pick b0 where it starts nor wherever r0 can put it, r0 cannot put it on r1's side
    (each infeasible NLP proved by the solver's reach certificate)."""
    scene, _, _ = crafted_problem("handover")
    for text in ["pick r1 b0", "pick r0 b0\nplace r0 b0 table1", "pick r0 b0\nplace r0 b0 pad1",
                 "pick r0 b0\nplace r0 b0 table\npick r1 b0", "pick r0 b0\nplace r0 b0 pad0\npick r1 b0"]:
        r = solve(build_nlp(scene, parse_actions(text, scene)), restarts=1)
        assert not r.feasible and "beyond reach" in (r.certificate or ""), (text, r.certificate)
    for text in ["pick r0 b0\nplace r0 b0 table", "pick r0 b0\nplace r0 b0 pad0"]:  # r0's own side: fine
        assert solve(build_nlp(scene, parse_actions(text, scene)), restarts=1).feasible


def test_no_plan_is_proved_by_pruning_not_by_a_timeout():
    scene, text, _ = crafted_problem("unreachable")
    r = plan(scene, parse_goal(text, scene), "general1", max_length=4, restarts=1)
    assert r.status == "no-plan" and r.exhausted_lengths == [2, 3, 4]
    assert r.candidates_solved == 1 and r.prefixes_pruned + r.candidates_pruned >= 2
    # the one stored conflict was checked from fresh starts first (counted inside extraction)
    assert len(r.conflicts) == 1 and r.verification_nlps == 1 and r.conflicts_refuted == 0
    assert 0 < r.verification_time_s <= r.extraction_time_s
    off = plan(scene, parse_goal(text, scene), "general1", max_length=4, restarts=1, verify_restarts=0)
    assert off.status == "no-plan" and off.verification_nlps == 0
    v = verify_pruned(scene, r.pruned_samples, n=10, restarts=1)
    assert v["checked"] >= 1 and v["feasible"] == []


def test_recheck_refutes_a_false_conflict_and_keeps_a_true_one():
    """recheck_conflicts solves each stored conflict again from fresh starts: the unreachable
    problem's conflict stays infeasible; a feasible variable set passed off as a conflict solves."""
    scene, text, _ = crafted_problem("unreachable")
    r = plan(scene, parse_goal(text, scene), "general1", max_length=2, restarts=1)
    ((acts, names),) = stored_conflicts(r)
    assert recheck_conflicts(scene, [(acts, names)], restarts=2) == {"checked": 1, "infeasible": 1, "feasible": []}
    hand, _, _ = crafted_problem("handover")
    acts = ("pick r0 b0", "place r0 b0 table")
    nlp = build_nlp(hand, parse_actions("\n".join(acts), hand))
    false = tuple(nlp.variable_names[:3])
    assert solve(nlp, list(false), restarts=1).feasible
    v = recheck_conflicts(hand, [(acts, false), (acts, false), (acts, false)], restarts=2)
    assert v["checked"] == 1 and v["infeasible"] == 0  # duplicates are checked once
    assert v["feasible"] == [[list(acts), sorted(false, key=nlp._index.__getitem__)]]


def test_extraction_restarts_reach_the_extraction_oracle_only(monkeypatch):
    import fnlp_bench.plan.planner as planner

    seen = []

    class Recording(planner.SolverOracle):
        def __init__(self, nlp, **kw):
            seen.append(kw["restarts"])
            super().__init__(nlp, **kw)

    monkeypatch.setattr(planner, "SolverOracle", Recording)
    scene, text, _ = crafted_problem("unreachable")
    r = plan(scene, parse_goal(text, scene), "general1", max_length=4, restarts=2, extraction_restarts=1)
    assert r.status == "no-plan" and seen == [1]  # one extraction, its oracle at 1 restart
    seen.clear()
    plan(scene, parse_goal(text, scene), "general1", max_length=4, restarts=2)
    assert seen == [2]  # default: the candidate solve's restarts
    with pytest.raises(UserError, match="extraction_restarts must be >= 1"):
        plan(scene, parse_goal(text, scene), "general1", extraction_restarts=0)


def test_time_budget_stops_inside_the_search():
    scene, text, _ = crafted_problem("obstacle")
    r = plan(scene, parse_goal(text, scene), "expert", time_budget_s=0.0)
    assert r.status == "budget" and r.candidates_solved == 0 and r.plan is None


def test_unknown_method_and_missing_run_are_user_errors():
    scene, text, _ = crafted_problem("unreachable")
    with pytest.raises(UserError, match="unknown planner method"):
        plan(scene, parse_goal(text, scene), "gnn+x")
    with pytest.raises(UserError, match="--run"):
        plan(scene, parse_goal(text, scene), "gnn+e")


@pytest.fixture(scope="module")
def scorer():
    return _scorer()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["handover", "obstacle"])
def test_crafted_problems_have_their_known_plan_by_every_method(name, scorer):
    scene, text, length = crafted_problem(name)
    goal = parse_goal(text, scene)
    plans = {}
    for method in ["expert", "general1", "general2", "gnn+e", "gnn+g1"]:
        r = plan(scene, goal, method, max_length=length, scorer=scorer)
        assert r.status == "plan" and len(r.plan) == length and r.check["ok"], (method, r.summary())
        robots = {x for a in r.plan for x in a.robots}
        if name == "handover":  # pad1 is out of reach of r0, b0 out of reach of r1, no shared support
            assert robots == {"r0", "r1"} and any(a.kind == "handover" for a in r.plan)
        else:  # an obstacle is moved before b0 is placed
            assert r.plan[0].obj in ("o0", "o1")
        v = verify_pruned(scene, r.pruned_samples, n=50)
        assert v["feasible"] == [], (method, v)
        plans[method] = tuple(str(a) for a in r.plan)
    if name == "handover":  # the only plan of length 3
        assert set(plans.values()) == {("pick r0 b0", "handover r0 r1 b0", "place r1 b0 pad1")}, plans
    else:
        # Solver misses: the first candidate in search order that moves o0 to the table is feasible
        # (a witness PyBullet accepts) but its first solve fails at 1-10 restarts; general1's
        # extraction finds the witness, the other methods' extraction returns a false conflict
        # (the solver misses on its subsets too) and the next candidate, o0 moved within pad0, is
        # their plan.  Same length, both checked; which one a method takes is not a property of it.
        assert set(plans.values()) <= {("pick r0 o0", "place r0 o0 table", "pick r0 b0", "place r0 b0 pad0"),
                                       ("pick r0 o0", "place r0 o0 pad0", "pick r0 b0", "place r0 b0 pad0")}, plans


@pytest.mark.slow
def test_fifty_pruned_candidates_are_infeasible():
    """Soundness of the conflict database at scale: >= 50 prefixes it pruned on problem-set goals
    (expert conflicts; several per goal) are each infeasible when solved."""
    from pathlib import Path

    from fnlp_bench.core.scene import Scene
    from fnlp_bench.plan.problems import load_problems

    root = Path(__file__).resolve().parents[2] / "datasets" / "problems"
    checked = infeasible = 0
    for p in load_problems("tamp-mini-v1", root):
        if p["setting"] == "actions" or checked >= 50:
            continue
        scene = Scene.from_json(p["scene_json"])
        r = plan(scene, parse_goal(p["goal"], scene), "expert", time_budget_s=120)
        v = verify_pruned(scene, r.pruned_samples, n=50 - checked)
        assert v["feasible"] == [], (p["id"], v)
        checked += v["checked"]
        infeasible += v["infeasible"]
    assert checked >= 50 and infeasible == checked


def test_pruner_entries_per_transition_are_those_of_the_full_nlp():
    """The pruner's index entries, cached per transition (action, state, grasp modes, moved set),
    equal those of each prefix's own full NLP, while most prefixes reuse a cached transition."""
    import itertools
    from pathlib import Path

    from fnlp_bench.core.scene import Scene
    from fnlp_bench.nlp import build_nlp
    from fnlp_bench.plan.conflictdb import ConflictDB, PrefixIndex
    from fnlp_bench.plan.planner import PlanResult, _Pruner
    from fnlp_bench.plan.problems import load_problems
    from fnlp_bench.plan.search import CandidateSearch

    root = Path(__file__).resolve().parents[2] / "datasets" / "problems"
    p = next(p for p in load_problems("tamp-mini-v2", root) if p["setting"] == "blocks")
    scene = Scene.from_json(p["scene_json"])
    seen: list[tuple] = []
    search = CandidateSearch(scene, parse_goal(p["goal"], scene), 5, prune=lambda pre: seen.append(pre) or False)
    list(itertools.islice(search.candidates(), 200))
    db = ConflictDB()
    pruner = _Pruner(scene, db, PlanResult("no-plan", "expert", p["goal"], 5))
    pairs = 0
    for pre in list(dict.fromkeys(seen))[:400]:
        full = PrefixIndex.keyframe_entries(build_nlp(scene, pre, x0=False))
        for t in range(len(pre) + 1):
            assert pruner.entries(pre, t) == [(db.intern(k), ts) for k, ts in full[t]], (pre, t)
            pairs += 1
    assert pairs > 1000 and pruner.builds < pairs / 3


def test_grasp_modes_let_the_planner_hand_the_short_block_over_from_the_side():
    """With the 0.15 m block a top/top handover is infeasible, so top grasps alone give no plan up to
    3 actions (proved); with side grasps the receiver takes it from the side."""
    import dataclasses

    from fnlp_bench.core.scene import Object
    from fnlp_bench.errors import UserError

    scene, goal, _ = crafted_problem("handover")
    short = dataclasses.replace(scene, objects=(Object("b0", "block", (0.06, 0.15, 0.09), "table", (-0.15, 0.0, 0.0)),))
    g = parse_goal(goal, short)
    top = plan(short, g, "expert", max_length=3)
    assert top.status == "no-plan" and top.summary()["grasp_modes"] == ["top"]
    side = plan(short, g, "expert", max_length=3, grasp_modes=("top", "side"))
    assert side.status == "plan" and [str(a) for a in side.plan] == \
        ["pick r0 b0", "handover r0 r1 b0 side", "place r1 b0 pad1"] and side.check["ok"]
    with pytest.raises(UserError, match="unknown grasp mode"):
        plan(short, g, "expert", grasp_modes=("sideways",))

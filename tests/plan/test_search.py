"""The candidate search: shortest first, exactly the goal-reaching sequences, an admissible bound."""

import itertools

from fnlp_bench.core import apply, initial_state
from fnlp_bench.core.goals import parse_goal
from fnlp_bench.plan.crafted import crafted_problem
from fnlp_bench.plan.search import CandidateSearch, actions_from, lower_bound


def _brute(scene, goal, L):
    out = []

    def rec(state, path):
        if len(path) == L:
            if goal.satisfied(state):
                out.append(tuple(path))
            return
        for a in actions_from(state, scene, goal):
            rec(apply(state, a, scene), path + [a])

    rec(initial_state(scene), [])
    return out


def test_candidates_are_all_goal_sequences_in_length_order():
    scene, text, _ = crafted_problem("obstacle")
    goal = parse_goal(text, scene)
    got = list(CandidateSearch(scene, goal, 4).candidates())
    want = list(itertools.chain.from_iterable(_brute(scene, goal, L) for L in range(5)))
    assert got == want and len(got) > 3
    assert [len(c) for c in got] == sorted(len(c) for c in got)


def test_lower_bound_never_exceeds_the_true_distance():
    scene, _, _ = crafted_problem("obstacle")
    goal = parse_goal("on o0 b0, on b0 pad0", scene)
    cands = list(CandidateSearch(scene, goal, 6).candidates())
    assert cands
    assert lower_bound(goal, initial_state(scene)) <= min(len(c) for c in cands)


def test_cut_abandons_the_prefix_only():
    scene, text, _ = crafted_problem("handover")
    goal = parse_goal(text, scene)
    s = CandidateSearch(scene, goal, 3)
    seen = []
    for c in s.candidates():
        seen.append(c)
        if len(c) == 3 and str(c[0]) == "pick r0 b0":
            s.cut(1)  # this iteration: every sequence starting with pick r0 b0 is dead
    three = [c for c in seen if len(c) == 3]
    assert str(three[0][0]) == "pick r0 b0" and all(str(c[0]) != "pick r0 b0" for c in three[1:])
    assert any(str(c[0]) == "pick r1 b0" for c in three)


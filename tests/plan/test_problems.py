"""Planning problem sets: the committed file is what the generator draws, and measured lengths
survive a rewrite."""

import json
from pathlib import Path

import pytest

from fnlp_bench.core.goals import parse_goal
from fnlp_bench.core.scene import Scene
from fnlp_bench.errors import UserError
from fnlp_bench.plan.crafted import crafted_problem
from fnlp_bench.plan.problems import (PROBLEM_SETS, load_problems, make_problems, record_lengths, shortest_refuted,
                                      write_problems)

ROOT = Path(__file__).resolve().parents[2] / "datasets" / "problems"


@pytest.fixture(scope="module")
def mini():
    return make_problems("tamp-mini-v1")


def test_committed_mini_set_is_the_generators(mini):
    stored = load_problems("tamp-mini-v1", ROOT)
    assert [(p["id"], p["goal"], p["scene_json"]) for p in stored] == \
        [(p["id"], p["goal"], p["scene_json"]) for p in mini]
    for p in stored:  # every goal parses in its scene; measured lengths are at least the symbolic bound
        scene = Scene.from_json(p["scene_json"])
        goal = parse_goal(p["goal"], scene)
        if p.get("first_feasible_length") is not None:
            assert p["first_feasible_length"] >= 2 * len(goal.relations)


def test_committed_full_set_is_the_generators_and_starts_with_the_mini_set(mini):
    full = make_problems("tamp-v1")
    stored = load_problems("tamp-v1", ROOT)
    assert [(p["id"], p["goal"], p["scene_json"]) for p in stored] == \
        [(p["id"], p["goal"], p["scene_json"]) for p in full]
    by_id = {p["id"]: p for p in full}
    assert all((by_id[p["id"]]["goal"], by_id[p["id"]]["scene_json"]) == (p["goal"], p["scene_json"]) for p in mini)
    assert sorted({p["setting"] for p in full}) == ["actions", "blocks", "robots"] and len(full) == 30


def test_record_lengths_survives_a_rewrite(tmp_path, mini):
    first = mini[0]["id"]
    path = record_lengths("tamp-mini-v1", {first: 6}, tmp_path, max_length=10)
    write_problems("tamp-mini-v1", tmp_path)  # a rewrite keeps what was measured
    got = {p["id"]: p for p in json.loads(path.read_text())["problems"]}
    assert got[first]["first_feasible_length"] == 6 and got[first]["measured_max_length"] == 10
    assert all(p["first_feasible_length"] is None for k, p in got.items() if k != first)


def test_unknown_set_is_a_user_error():
    with pytest.raises(UserError, match="unknown problem set 'tamp-v9'"):
        make_problems("tamp-v9")


def test_committed_refuted_sets_agree_and_record_their_refutation():
    """tamp-mini-v2 is tamp-v2's first 2 goals per setting; every problem says which length was refuted.
    A refutation is the staged solver's verdict: robots-08's shortest plan (4 actions) was found
    feasible by a later planner run (leaderboard/quick-v7/NOTES.md), and it is the only such problem."""
    full, mini = load_problems("tamp-v2", ROOT), load_problems("tamp-mini-v2", ROOT)
    assert PROBLEM_SETS["tamp-v2"].refuted and len(full) == 30
    key = lambda p: (p["id"], p["goal"], p["scene_json"], p["shortest_length"], p["shortest_candidates"])
    by_id = {p["id"]: key(p) for p in full}
    assert [key(p) for p in mini] == [by_id[p["id"]] for p in mini] and len(mini) == 6
    missed = set()
    for p in full:
        goal = parse_goal(p["goal"], Scene.from_json(p["scene_json"]))
        assert p["shortest_length"] >= 2 * len(goal.relations) and p["shortest_candidates"] >= 1
        if p.get("first_feasible_length") is not None:  # measured: the refuted length was not enough
            assert p["first_feasible_length"] >= p["shortest_length"]
            if p["first_feasible_length"] == p["shortest_length"]:
                missed.add(p["id"])
    assert missed == {"robots-08"}


def test_shortest_refuted_accepts_out_of_reach_goals_and_rejects_a_feasible_shortest_plan():
    scene, goal, _ = crafted_problem("handover")  # both 2-action plans are out of reach
    assert shortest_refuted(scene, parse_goal(goal, scene)) == (2, 2)
    p = next(p for p in load_problems("tamp-v1", ROOT) if p["id"] == "blocks-00")  # solved at its shortest length
    scene = Scene.from_json(p["scene_json"])
    assert p["first_feasible_length"] == 4 and shortest_refuted(scene, parse_goal(p["goal"], scene)) is None
    assert shortest_refuted(scene, parse_goal(p["goal"], scene), max_candidates=1) is None  # too many to solve


@pytest.mark.slow
def test_refuted_mini_set_is_the_generators():
    """Redraws tamp-mini-v2 (solves every shortest candidate of every draw: about a minute)."""
    stored = load_problems("tamp-mini-v2", ROOT)
    drawn = make_problems("tamp-mini-v2")
    assert [(p["id"], p["goal"], p["scene_json"], p["shortest_length"]) for p in stored] == \
        [(p["id"], p["goal"], p["scene_json"], p["shortest_length"]) for p in drawn]

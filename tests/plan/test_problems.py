"""Planning problem sets: the committed file is what the generator draws, and measured lengths
survive a rewrite."""

import json
from pathlib import Path

import pytest

from fnlp_bench.core.goals import parse_goal
from fnlp_bench.core.scene import Scene
from fnlp_bench.errors import UserError
from fnlp_bench.plan.problems import load_problems, make_problems, record_lengths, write_problems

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

"""Goal parsing: the language, satisfaction and the one-line errors."""

import pytest

from fnlp_bench.core import initial_state, parse_actions, simulate
from fnlp_bench.core.goals import On, parse_goal
from fnlp_bench.errors import UserError
from fnlp_bench.plan.crafted import crafted_problem


@pytest.fixture
def scene():
    return crafted_problem("obstacle")[0]  # table, pad0; r0; b0, o0, o1


def test_on_conjunction_and_tower(scene):
    g = parse_goal("on b0 pad0, on o0 b0 and on o1 table", scene)
    assert g.relations == (On("b0", "pad0"), On("o0", "b0"), On("o1", "table"))
    t = parse_goal("tower b0 o0 o1 on table", scene)
    assert t.relations == (On("b0", "table"), On("o0", "b0"), On("o1", "o0"))


def test_satisfaction(scene):
    g = parse_goal("on b0 pad0", scene)
    assert not g.satisfied(initial_state(scene))
    states = simulate(scene, parse_actions("pick r0 b0\nplace r0 b0 pad0", scene))
    assert g.satisfied(states[-1]) and g.unsatisfied(states[1]) == [On("b0", "pad0")]


@pytest.mark.parametrize("text, words", [
    ("on b9 pad0", "unknown object 'b9'"),
    ("on b0 r0", "is a robot"),
    ("on b0 b0", "cannot rest on itself"),
    ("on b0 o0, on o0 b0", "cycle"),
    ("on b0 pad0, on b0 table", "both"),
    ("on o0 b0, on o1 b0", "at most one object"),
    ("in b0 pad0", "unknown goal"),
    ("on b0", "takes 2 names"),
    ("tower b0 o0 pad0", "tower BOTTOM"),
    ("", "empty goal"),
])
def test_errors_are_one_line(scene, text, words):
    with pytest.raises(UserError) as e:
        parse_goal(text, scene)
    assert words in str(e.value) and "\n" not in str(e.value)

"""Tests for fnlp_bench.core.actions."""

from __future__ import annotations

import pytest

from fnlp_bench.core.actions import (
    Action,
    InvalidAction,
    SymbolicState,
    apply,
    format_actions,
    initial_state,
    load_actions,
    parse_action,
    parse_actions,
    simulate,
    successor,
    valid_actions,
)
from fnlp_bench.errors import UserError
from fnlp_bench.core.sampling import random_scene


@pytest.fixture(scope="module")
def scene():
    return random_scene(0, n_robots=3, n_blocks=4, n_obstacles=1, n_pads=2)


def test_str_round_trip():
    for text, action in [
        ("pick r0 b1", Action("pick", "r0", "b1")),
        ("place r0 b1 pad0", Action("place", "r0", "b1", "pad0")),
        ("handover r0 r1 b1", Action("handover", "r0", "b1", "r1")),
    ]:
        assert parse_action(text) == action
        assert str(action) == text
        assert parse_action(str(action)) == action
    assert parse_action("  PICK   r0 b1   # comment") == Action("pick", "r0", "b1")


def test_parse_errors(scene):
    with pytest.raises(UserError, match="unknown action 'pik'; did you mean 'pick'"):
        parse_action("pik r0 b1")
    with pytest.raises(UserError, match="place takes 3 names, got 2; use 'place ROBOT OBJECT SUPPORT'"):
        parse_action("place r0 b1")
    with pytest.raises(UserError, match="pick takes 2 names, got 4"):
        parse_action("pick r0 b1 b2 side")
    with pytest.raises(UserError, match="unknown grasp mode 'table'"):
        parse_action("pick r0 b1 table")
    with pytest.raises(UserError, match="unknown object 'b9'; did you mean 'b0'"):
        parse_action("pick r0 b9", scene)
    with pytest.raises(UserError, match="unknown robot 'r5'; did you mean"):
        parse_action("pick r5 b1", scene)
    with pytest.raises(UserError, match="robot 'b1' is an object, not a robot"):
        parse_action("pick b1 b2", scene)
    with pytest.raises(UserError, match="unknown table or object 'pad7'; did you mean 'pad0'"):
        parse_action("place r0 b1 pad7", scene)
    with pytest.raises(UserError, match="receiving robot 'b2'"):
        parse_action("handover r0 b2 b1", scene)
    with pytest.raises(UserError):
        Action("jump", "r0", "b1")
    with pytest.raises(UserError):
        Action("place", "r0", "b1")


def test_parse_actions_lines(tmp_path, scene):
    text = "# plan\npick r0 b0\n\n  # comment only\nplace r0 b0 pad0  # on the pad\nhandover r1 r2 b1\n"
    acts = parse_actions(text)
    assert [str(a) for a in acts] == ["pick r0 b0", "place r0 b0 pad0", "handover r1 r2 b1"]
    assert parse_actions(format_actions(acts)) == acts
    with pytest.raises(UserError, match=r"^line 5: unknown action 'plce'"):
        parse_actions("pick r0 b0\n\n#x\nplace r0 b0 b1\nplce r0 b0 b1")
    with pytest.raises(UserError, match=r"^line 2: 'pick r0 bb0': unknown object 'bb0'; did you mean 'b0'"):
        parse_actions("pick r0 b0\npick r0 bb0", scene)
    p = tmp_path / "plan.txt"
    p.write_text(text)
    assert load_actions(p, scene) == acts
    p.write_text("pick r0 b0\nplace r0\n")
    with pytest.raises(UserError, match=r"plan\.txt: line 2: .*place takes 3 names"):
        load_actions(p)
    with pytest.raises(UserError, match="not found"):
        load_actions(tmp_path / "nope.txt")


def test_simulate_tower(scene):
    acts = parse_actions(
        """
        pick r0 b0
        place r0 b0 b1
        pick r1 b2
        handover r1 r2 b2
        place r2 b2 b0
        pick r0 b3
        place r0 b3 pad1
        """,
        scene,
    )
    states = simulate(scene, acts)
    assert len(states) == len(acts) + 1
    base = {"b0": "table", "b1": "table", "b2": "table", "b3": "table", "o0": "table"}
    expected = [
        dict(base),
        {**base, "b0": "r0"},
        {**base, "b0": "b1"},
        {**base, "b0": "b1", "b2": "r1"},
        {**base, "b0": "b1", "b2": "r2"},
        {**base, "b0": "b1", "b2": "b0"},
        {**base, "b0": "b1", "b2": "b0", "b3": "r0"},
        {**base, "b0": "b1", "b2": "b0", "b3": "pad1"},
    ]
    assert [s.parents for s in states] == expected
    assert states[0].holding == {"r0": None, "r1": None, "r2": None}
    assert states[1].holding["r0"] == "b0"
    assert states[4].holding == {"r0": None, "r1": None, "r2": "b2"}
    assert states[-1].holding == {"r0": None, "r1": None, "r2": None}
    assert states[5].support_chain("b2") == ["b0", "b1", "table"]
    assert hash(states[0]) == hash(initial_state(scene))


INVALID = [
    ("pick r0 b0\npick r0 b1", 2, "r0 already holds b0; place or hand it over first"),
    ("pick r0 b0\nplace r0 b2 b1", 2, "r0 does not hold b2 (it holds b0); pick b2 first"),
    ("pick r0 b0\nplace r0 b0 b1\nplace r0 b2 b1", 3, "r0 does not hold b2 (it holds nothing); pick b2 first"),
    ("pick r0 b0\nplace r0 b0 b1\npick r1 b1", 3, "b1 is not clear (b0 is on top of it); move b0 first"),
    ("pick r0 b0\nplace r0 b0 b0", 2, "cannot place b0 on itself"),
    ("pick r0 b0\nhandover r0 r0 b0", 2, "cannot hand b0 over from r0 to itself"),
    ("pick r0 b0\npick r1 b1\nhandover r0 r1 b0", 3, "receiving robot r1 already holds b1"),
    ("pick r0 b0\npick r1 b0", 2, "b0 is already held by r0"),
    ("pick r0 b0\npick r1 b1\nplace r0 b0 b1", 3, "support b1 is held by r1"),
    ("pick r0 b0\nplace r0 b0 b1\npick r1 b2\nplace r1 b2 b1", 4, "support b1 is not clear (b0 is on top of it)"),
    ("pick r0 o0\npick r0 b0", 2, "r0 already holds o0; place or hand it over first"),
    ("pick r0 b0\nplace r0 b0 pad3", 2, "unknown table or object 'pad3'; did you mean 'pad0'"),
    ("pick r0 b0\nplace r0 b0 r1", 2, "support 'r1' is a robot, not a table or object"),
    ("pick r9 b0", 1, "unknown robot 'r9'; did you mean"),
]


@pytest.mark.parametrize("text,step,reason", INVALID, ids=[c[2][:30] for c in INVALID])
def test_invalid_sequences(scene, text, step, reason):
    acts = parse_actions(text)
    with pytest.raises(InvalidAction) as ei:
        simulate(scene, acts)
    e = ei.value
    assert e.step == step
    assert e.action == acts[step - 1]
    assert reason in e.reason
    assert str(e).startswith(f"step {step} '{acts[step - 1]}': ")
    assert isinstance(e, UserError)


def test_error_message_format(scene):
    acts = parse_actions("pick r0 b0\nplace r0 b0 b1\nplace r0 b2 b1")
    with pytest.raises(InvalidAction) as ei:
        simulate(scene, acts)
    assert str(ei.value) == "step 3 'place r0 b2 b1': r0 does not hold b2 (it holds nothing); pick b2 first"


def test_apply_does_not_mutate(scene):
    s0 = initial_state(scene)
    before = (dict(s0.parents), dict(s0.holding))
    s1 = apply(s0, Action("pick", "r0", "b0"), scene)
    assert (s0.parents, s0.holding) == before
    assert s1.parents["b0"] == "r0"


def test_valid_actions_agree_with_apply(scene):
    import random

    rnd = random.Random(0)
    names = [*scene.robot_names, *scene.object_names, *scene.table_names]
    for episode in range(20):
        state = initial_state(scene)
        for _ in range(12):
            va = valid_actions(state, scene)
            assert va, "some action is always possible"
            assert len(set(va)) == len(va)
            for a in va:
                nxt = apply(state, a, scene)  # must not raise
                assert successor(state, a) == nxt  # the search's unchecked step agrees
            # every other well-formed action is rejected
            for kind in ("pick", "place", "handover"):
                for r in scene.robot_names:
                    for o in scene.object_names:
                        targets = [None] if kind == "pick" else (scene.robot_names if kind == "handover" else names)
                        for t in targets:
                            a = Action(kind, r, o, t)
                            if a in va:
                                continue
                            with pytest.raises(InvalidAction):
                                apply(state, a, scene)
            state = apply(state, rnd.choice(va), scene)
            # invariants: holding and parents consistent
            for r, o in state.holding.items():
                if o is not None:
                    assert state.parents[o] == r
            for o, p in state.parents.items():
                if p in state.holding:
                    assert state.holding[p] == o


def test_valid_actions_initial(scene):
    va = valid_actions(initial_state(scene), scene)
    # 3 robots x 5 movable objects (4 blocks + 1 obstacle: obstacles are movable too)
    assert len(va) == 15 and all(a.kind == "pick" for a in va)
    s = apply(initial_state(scene), Action("pick", "r0", "b0"), scene)
    va = valid_actions(s, scene)
    places = {a.target for a in va if a.kind == "place"}
    assert places == {"table", "pad0", "pad1", "b1", "b2", "b3", "o0"}
    assert {a.target for a in va if a.kind == "handover"} == {"r1", "r2"}
    assert isinstance(s, SymbolicState)


def test_grasp_modes_parse_and_round_trip(scene):
    """An optional last token of pick / handover is the taking robot's grasp mode; none = top,
    written as nothing, so old text parses and formats unchanged."""
    assert parse_action("pick r0 b1") == Action("pick", "r0", "b1") == parse_action("pick r0 b1 top")
    a = parse_action("pick r0 b1 side", scene)
    assert a.grasp == "side" and str(a) == "pick r0 b1 side"
    h = parse_action("handover r0 r1 b1 side-flip", scene)
    assert (h.robot, h.target, h.obj, h.grasp) == ("r0", "r1", "b1", "side-flip")
    assert str(h) == "handover r0 r1 b1 side-flip"
    assert str(parse_action("handover r0 r1 b1 top")) == "handover r0 r1 b1"
    with pytest.raises(UserError, match="unknown grasp mode 'sid'; did you mean 'side'"):
        parse_action("pick r0 b1 sid")
    with pytest.raises(UserError, match="place takes 3 names, got 4"):
        parse_action("place r0 b1 pad0 side")
    with pytest.raises(UserError, match="place takes no grasp mode"):
        Action("place", "r0", "b1", "pad0", grasp="side")

"""The planner table on two crafted problems: rows a script can read, the same plan by every
method, measured lengths, and the soundness count in the footer."""

import json

from fnlp_bench.bench.tamp import first_feasible_lengths, run_tamp, write_tamp
from fnlp_bench.plan.crafted import crafted_problem
from fnlp_bench.plan.problems import FORMAT


def _problem_set(root):
    probs = []
    for pid, setting, name in [("robots-00", "robots", "handover"), ("blocks-00", "blocks", "unreachable")]:
        scene, goal, _ = crafted_problem(name)
        probs.append({"id": pid, "setting": setting, "scene_json": scene.to_json(indent=None), "goal": goal,
                      "first_feasible_length": None})
    d = root / "crafted"
    d.mkdir()
    (d / "problems.json").write_text(json.dumps({"format": FORMAT, "name": "crafted", "problems": probs}))


def test_tamp_table_on_crafted_problems(tmp_path):
    _problem_set(tmp_path)
    res = run_tamp(None, "crafted", ["expert", "general1"], root=tmp_path, max_length=4, verify=10)
    rows = {(r["setting"], r["method"]): r for r in res["rows"]}
    assert set(rows) == {(s, m) for s in ("blocks", "robots") for m in ("expert", "general1")}
    for r in rows.values():
        assert {"setting", "method", "goals", "solved", "extraction_nlps", "extraction_time_s",
                "total_time_s"} <= set(r) and r["goals"] == 1
    assert rows["robots", "expert"]["solved"] == 1 and rows["robots", "expert"]["plan_lengths"] == [3]
    assert rows["blocks", "general1"]["solved"] == 0 and rows["blocks", "general1"]["no_plan"] == 1
    assert res["disagreements"] == []
    assert first_feasible_lengths(res) == {"robots-00": 3, "blocks-00": None}
    snd = res["soundness"]["blocks"]  # the unreachable problem prunes every candidate but one
    assert snd["checked"] >= 1 and snd["infeasible"] == snd["checked"]
    rc = res["conflict_recheck"]["blocks"]  # its one stored conflict is a true one (a reach certificate)
    assert rc["checked"] >= 1 and rc["feasible"] == [] and "conflict_samples" not in res["per_goal"][0]
    paths = write_tamp(res, tmp_path / "lb", "v")
    assert [p.name for p in paths] == ["tamp.json", "tamp.csv", "tamp.md"]
    assert json.loads(paths[0].read_text())["rows"] == res["rows"]
    md = paths[2].read_text()
    assert "| robots | expert | 1 | 1 | 3 |" in md and "Soundness of pruning:" in md
    assert "Stored conflicts solved again from 30 fresh starts: 0 of" in md


def test_workers_change_only_the_times(tmp_path):
    """Two worker processes plan the same (goal, method) pairs to the same plans and counts."""
    _problem_set(tmp_path)
    kw = dict(root=tmp_path, max_length=4, verify=4)
    one = run_tamp(None, "crafted", ["expert"], **kw)
    two = run_tamp(None, "crafted", ["expert"], workers=2, **kw)
    timeless = lambda res: [{k: v for k, v in g.items() if not k.endswith("_s")} for g in res["per_goal"]]
    assert timeless(one) == timeless(two) and two["workers"] == 2
    assert one["soundness"] == two["soundness"] and one["conflict_recheck"] == two["conflict_recheck"]


def test_planner_options_are_recorded_and_checked(tmp_path):
    """A table's planner settings (fnlp-bench tamp --verify-restarts ...) are in its JSON; an
    unknown setting is a one-line UserError before anything runs."""
    import pytest

    from fnlp_bench.errors import UserError
    from fnlp_bench.plan import PLANNER_OPTIONS

    _problem_set(tmp_path)
    res = run_tamp(None, "crafted", ["expert"], root=tmp_path, max_length=4, verify=0, limit=1,
                   options={"verify_restarts": 0, "extraction_restarts": 1})
    assert res["planner_options"] == {**PLANNER_OPTIONS, "verify_restarts": 0, "extraction_restarts": 1}
    assert all(g["verification_nlps"] == 0 for g in res["per_goal"])
    with pytest.raises(UserError, match="unknown planner option 'verify'"):
        run_tamp(None, "crafted", ["expert"], root=tmp_path, options={"verify": 3})


def test_disagreements_name_the_method_whose_plan_comes_later_in_search_order():
    from fnlp_bench.bench.tamp import plan_disagreements, search_rank
    from fnlp_bench.core.goals import parse_goal

    scene, goal, _ = crafted_problem("obstacle")
    g = parse_goal(goal, scene)
    first = ["pick r0 o0", "place r0 o0 table", "pick r0 b0", "place r0 b0 pad0"]
    later = ["pick r0 o0", "place r0 o0 pad0", "pick r0 b0", "place r0 b0 pad0"]
    assert search_rank(scene, g, first) < search_rank(scene, g, later) < search_rank(scene, g, first + first[:2])
    probs = [{"id": "x", "scene_json": scene.to_json(indent=None), "goal": goal}]
    per_goal = [{"id": "x", "method": "expert", "plan": later, "status": "plan"},
                {"id": "x", "method": "gnn+e", "plan": first, "status": "plan"},
                {"id": "x", "method": "general2", "plan": None, "status": "budget"}]
    (d,) = plan_disagreements(per_goal, probs)
    assert d["first"] == ["gnn+e"] and d["why"] == {"expert": "later", "general2": "budget"}
    assert plan_disagreements(per_goal[1:2], probs) == []

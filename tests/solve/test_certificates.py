"""Each infeasibility certificate of fnlp_bench.solve (a violated constant row, an empty Equal-chain
domain, the reach and wrist-reach bounds of Kin rows), triggered by a crafted NLP, plus a sampled
soundness check of the reach bounds against PyBullet's kinematics."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from fnlp_bench.core import robot as rb
from fnlp_bench.core.actions import Action
from fnlp_bench.core.scene import Object, Robot, Scene, Table
from fnlp_bench.core.world import BulletWorld
from fnlp_bench.nlp import build_nlp
from fnlp_bench.solve import FEASIBILITY_TOL, ReducedProblem, solve
from fnlp_bench.solve.certificates import WRIST_OFFSET, WRIST_REACH, constant_rows_violation, reach_certificate

TABLE = Table("table", 0.0, 0.0, 0.0, (2.3, 1.24, 0.1), 0.6)
R0 = Robot("r0", -0.4, -0.3, 0.6, math.pi / 2)
R1 = Robot("r1", 0.4, -0.3, 0.6, math.pi / 2)
PAD = Table("pad0", -0.75, 0.0, 0.0, (0.2, 0.2, 0.04), 0.64)
BLOCK = (0.06, 0.15, 0.09)


def _scene(*objects):
    s = Scene((TABLE, PAD), (R0, R1), tuple(objects))
    s.validate()
    return s


def _replace(nlp, old, new):
    return dataclasses.replace(nlp, constraints=[new if c is old else c for c in nlp.constraints])


def _pick_at(x: float, y: float):
    return build_nlp(_scene(Object("b0", "block", BLOCK, "table", (x, y, 0.0))), [Action("pick", "r0", "b0")])


def _gap(text: str) -> float:
    return float(re.search(r"beyond reach by ([0-9.]+) m", text).group(1))


# ----------------------------------------------------------------------------------------------
# a violated row over constants only
# ----------------------------------------------------------------------------------------------
def test_constant_row_certificate_names_the_violated_row():
    nlp = build_nlp(_scene(Object("b0", "block", BLOCK, "table", (-0.4, 0.15, 0.0)),
                           Object("o0", "obstacle", (0.06, 0.3, 0.2), "table", (-0.2, 0.15, 0.0))),
                    [Action("pick", "r0", "b0")])
    sub = ["A[b0,0]", "a[b0,0]", "A[o0,0]", "a[o0,0]"]  # all constant: the start poses
    assert constant_rows_violation(ReducedProblem(nlp, sub), FEASIBILITY_TOL) is None
    assert solve(nlp, sub).feasible
    c = next(c for c in nlp.constraints if c.name == "Collision/object-object(A[b0,0], A[o0,0])")
    # b0 made 0.4 m longer in x: its box now reaches 0.23 m from x = -0.4, o0's face is at -0.23
    bad = _replace(nlp, c, dataclasses.replace(c, params={**c.params, "half1": c.params["half1"] + [0.2, 0, 0]}))
    text = constant_rows_violation(ReducedProblem(bad, sub), FEASIBILITY_TOL)
    assert text and text.endswith(c.name)
    viol = float(re.search(r"violated by ([0-9.e+-]+)", text).group(1))
    assert viol >= 0.06 - 1e-9  # at least the geometric overlap, 0.23 + 0.03 - 0.2 m
    r = solve(bad, sub)
    assert not r.feasible and r.status == "certified" and r.certificate == text
    # the same row is no certificate once one of its arguments is free (b0 after the pick)
    assert constant_rows_violation(ReducedProblem(bad, ["A[b0,1]", "a[b0,1]", "A[o0,1]", "a[o0,1]"]),
                                   FEASIBILITY_TOL) is None


# ----------------------------------------------------------------------------------------------
# an Equal chain whose members' bounds do not intersect
# ----------------------------------------------------------------------------------------------
def test_empty_equal_chain_domain_is_certified():
    nlp = build_nlp(_scene(Object("b0", "block", BLOCK, "table", (-0.4, 0.15, 0.0)),
                           Object("b1", "block", BLOCK, "table", (0.4, 0.15, 0.0))),
                    [Action("pick", "r0", "b0"), Action("place", "r0", "b0", "pad0")])
    chain = ["a[b1,0]", "a[b1,1]", "a[b1,2]"]  # b1 never moves: Equal(a[b1,0], a[b1,1]), Equal(a[b1,1], a[b1,2])
    assert ReducedProblem(nlp, chain).infeasible_reason is None
    ref = next(c for c in nlp.constraints if c.type == "Ref" and c.variables == ("a[b1,2]",))
    shift = np.array([0.1, 0.0, 0.0, 0.0])  # a[b1,2] pinned 0.1 m away from where a[b1,0] is pinned
    bad = _replace(nlp, ref, dataclasses.replace(ref, params={**ref.params, "lo": ref.params["lo"] + shift,
                                                               "hi": ref.params["hi"] + shift}))
    reason = ReducedProblem(bad, chain).infeasible_reason
    assert reason and reason.startswith("empty domain for a[b1,") and "Equal chain" in reason
    r = solve(bad, chain)
    assert not r.feasible and r.status == "certified" and r.certificate == reason
    # without the middle link there is no chain: each end alone is feasible
    assert ReducedProblem(bad, ["a[b1,0]", "a[b1,2]"]).infeasible_reason is None
    assert solve(bad, ["a[b1,0]", "a[b1,2]"]).feasible


# ----------------------------------------------------------------------------------------------
# reach bounds
# ----------------------------------------------------------------------------------------------
def test_reach_bound_fires_beyond_reach_and_grows_with_the_distance():
    near = _pick_at(-0.4, 0.15)
    assert reach_certificate(ReducedProblem(near, near.variable_names)) is None
    sh = rb.shoulder_point(near.bases["r0"])
    no_pd = lambda n: [v for v in n.variable_names if v != "A[b0,1]"]  # noqa: E731  (no upright grasp row)
    gaps, dists = [], []
    for x, y in [(-1.05, 0.54), (0.4, 0.55), (1.1, 0.55)]:
        nlp = _pick_at(x, y)
        text = reach_certificate(ReducedProblem(nlp, no_pd(nlp)))
        assert text and text.startswith("r0 cannot reach b0") and text.endswith("Kin/pick(a[b0,0], a[b0,1], q[r0,1])")
        gaps.append(_gap(text))
        dists.append(float(np.linalg.norm(np.array([x, y, 0.6 + BLOCK[2] / 2]) - sh)))
        r = solve(nlp, no_pd(nlp))
        assert not r.feasible and r.certificate == text
    # gap = |centre - shoulder| - MAX_REACH - rho, the same rho for the same grasp bounds
    assert np.diff(gaps) == pytest.approx(np.diff(dists), abs=2e-3)
    # and rho is the largest grasp offset the Grasp bounds allow
    g = next(c for c in near.constraints if c.type == "Grasp")
    rho = float(np.linalg.norm(np.maximum(np.abs(g.params["lo"][:3]), np.abs(g.params["hi"][:3]))))
    assert dists[0] - rb.MAX_REACH - gaps[0] == pytest.approx(rho, abs=1e-3)


def test_wrist_reach_bound_needs_the_upright_grasp_row():
    """At 0.58 m in front of r0's base the grasp point is within MAX_REACH of the shoulder, but
    with the grasp axis vertical (the gripper PoseDiff in the subgraph) the wrist is not within
    WRIST_REACH: only the wrist bound certifies it."""
    nlp = _pick_at(-0.4, 0.58)
    full = reach_certificate(ReducedProblem(nlp, nlp.variable_names))
    assert full and full.startswith("r0 cannot reach b0") and _gap(full) > 0
    assert reach_certificate(ReducedProblem(nlp, [v for v in nlp.variable_names if v != "A[b0,1]"])) is None
    # independent: the solver without certificates finds no solution either
    assert not solve(nlp, certify=False).feasible


@pytest.fixture(scope="module")
def world():
    w = BulletWorld(_scene(Object("b0", "block", BLOCK, "table", (-0.4, 0.15, 0.0))))
    yield w
    w.close()


def _bullet_points(world, q):
    world.set_robot("r0", q)
    c, rid = world.client, world.body_ids["r0"]
    p_g, R = world.grasp_frame("r0")
    wrist = np.array(c.getLinkState(rid, 6, computeForwardKinematics=1)[4])
    return p_g, R, wrist


def test_reach_bounds_hold_on_sampled_configurations(world):
    """Sampled soundness: for 2000 random joint vectors within the limits, PyBullet's grasp point
    is within MAX_REACH and its link-6 origin within WRIST_REACH of the shoulder."""
    nlp = _pick_at(-0.4, 0.15)
    lo, hi = nlp.bounds["q[r0,1]"]
    sh = rb.shoulder_point(nlp.bases["r0"])
    rng = np.random.default_rng(0)
    worst_g, worst_w = 0.0, 0.0
    for _ in range(2000):
        p_g, _, wrist = _bullet_points(world, rng.uniform(lo, hi))
        worst_g = max(worst_g, float(np.linalg.norm(p_g - sh)))
        worst_w = max(worst_w, float(np.linalg.norm(wrist - sh)))
    assert worst_g <= rb.MAX_REACH + 1e-6 and worst_w <= WRIST_REACH + 1e-6
    assert worst_w > 0.9 * WRIST_REACH  # the samples do explore the bound


def test_wrist_point_is_above_the_grasp_point_when_the_grasp_axis_is_vertical(world):
    nlp = _pick_at(-0.4, 0.15)
    r = solve(nlp)
    assert r.feasible
    p_g, R, wrist = _bullet_points(world, r.witness["q[r0,1]"])
    assert R[2, 2] == pytest.approx(-1.0, abs=1e-6)
    np.testing.assert_allclose(wrist, p_g + WRIST_OFFSET * np.array([0.0, 0.0, 1.0]), atol=1e-4)

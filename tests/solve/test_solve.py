"""Tests for fnlp_bench.solve.slsqp: the reduced problem's Jacobians and crafted feasibility verdicts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fnlp_bench.core.actions import Action
from fnlp_bench.solve import check_witness
from fnlp_bench.nlp import build_nlp
from fnlp_bench.core.scene import Object, Robot, Scene, Table
from fnlp_bench.core.sampling import random_scene
from fnlp_bench.core.sampling import random_sequence
from fnlp_bench.solve import FEASIBILITY_TOL, ReducedProblem, solve

# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
TABLE = Table("table", 0.0, 0.0, 0.0, (2.3, 1.24, 0.1), 0.6)
R0 = Robot("r0", -0.4, -0.3, 0.6, math.pi / 2)
R1 = Robot("r1", 0.4, -0.3, 0.6, math.pi / 2)
BLOCK = (0.06, 0.15, 0.09)
OBSTACLE = (0.06, 0.3, 0.2)
PICK_PLACE = [Action("pick", "r0", "b0"), Action("place", "r0", "b0", "pad0")]


def pad(name: str, x: float, y: float, yaw: float = 0.0) -> Table:
    return Table(name, x, y, yaw, (0.2, 0.2, 0.04), 0.64)


def scene_of(*objects: Object, robots=(R0, R1), pads=(pad("pad0", -0.75, 0.0),)) -> Scene:
    s = Scene((TABLE, *pads), tuple(robots), tuple(objects))
    s.validate()
    return s


def random_instance(seed: int):
    scene = random_scene(seed)
    actions = random_sequence(scene, 4 + seed % 4, np.random.default_rng(seed))
    return build_nlp(scene, actions)


def fd(fun, x, eps):
    f0 = fun(x)
    J = np.zeros((len(f0), len(x)))
    for j in range(len(x)):
        xp, xm = x.copy(), x.copy()
        xp[j] += eps
        xm[j] -= eps
        J[:, j] = (fun(xp) - fun(xm)) / (2 * eps)
    return J


def violation_report(nlp, values, k=5) -> str:
    v = sorted(nlp.violations(values), key=lambda cv: -cv[1])[:k]
    return "; ".join(f"{c.name}: {x:.4f}" for c, x in v)


# ----------------------------------------------------------------------------------------------
# the reduced problem
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [1, 2])
def test_reduced_problem_jacobians(seed):
    nlp = random_instance(seed)
    rp = ReducedProblem(nlp, nlp.variable_names)
    assert rp.n_free > 0 and rp.n_eq > 0 and rp.n_in > 0
    rng = np.random.default_rng(seed)
    x = rp.x_from_values(nlp.x0)
    x = rp.clip(x + rng.normal(0.0, 0.01, rp.n_free))
    x = np.clip(x, rp.lower + 1e-4, rp.upper - 1e-4)  # FD steps stay inside the bounds
    heq, Jeq, hin, Jin = rp.evaluate(x)
    assert heq.shape == (rp.n_eq,) and hin.shape == (rp.n_in,)
    assert Jeq.shape == (rp.n_eq, rp.n_free) and Jin.shape == (rp.n_in, rp.n_free)
    eps = 1e-6
    Feq = fd(lambda z: rp.evaluate(z)[0].copy(), x, eps)
    Fin = fd(lambda z: rp.evaluate(z)[2].copy(), x, eps)
    # equality rows are smooth everywhere
    np.testing.assert_allclose(Jeq, Feq, atol=1e-6, rtol=1e-6)
    # inequality rows: collision rows are hard minima; a row whose argmin switches inside the FD
    # window shows up as finite differences that depend on the step size -- skip only those
    Fin2 = fd(lambda z: rp.evaluate(z)[2].copy(), x, eps / 8)
    bad = np.max(np.abs(Jin - Fin), axis=1) > 1e-6 + 1e-6 * np.max(np.abs(Fin), axis=1)
    kink = np.max(np.abs(Fin - Fin2), axis=1) > 1e-5
    assert not np.any(bad & ~kink), np.nonzero(bad & ~kink)[0]
    assert kink.sum() <= 0.05 * rp.n_in + 1
    # the cache returns the same arrays for the same x
    assert rp.evaluate(x.copy())[0] is rp.evaluate(x)[0]


@pytest.mark.parametrize("seed", [1, 2])
def test_reduced_problem_values_match_full_nlp(seed):
    """The witness of x (A substituted through PoseDiff) satisfies every PoseDiff pose row."""
    nlp = random_instance(seed)
    rp = ReducedProblem(nlp, nlp.variable_names)
    rng = np.random.default_rng(seed)
    x = rp.clip(rp.x_from_values(nlp.x0) + rng.normal(0.0, 0.01, rp.n_free))
    vals, _, _ = rp.values(x, with_jac=False)
    assert set(vals) == set(nlp.variable_names)
    for c in nlp.constraints:
        h, _ = c.evaluate(nlp.constraint_args(c, vals))
        if c.type == "PoseDiff":
            assert np.max(np.abs(h[:4])) < 1e-9, c.name
        if c.type == "Equal":
            assert np.max(np.abs(h)) < 1e-9, c.name
        if c.type in ("Ref", "Grasp", "Pos"):
            ne = c.n_eq
            assert np.max(np.abs(h[:ne]), initial=0.0) < 1e-9 and np.max(h[ne:], initial=0.0) <= 1e-9, c.name
    # the reduced violation equals the full one on the rows the solver keeps
    heq, _, hin, _ = rp.evaluate(x)
    full = nlp.max_violation(vals)
    red = max(np.max(np.abs(heq), initial=0.0), np.max(hin, initial=0.0))
    assert red <= full + 1e-9


def test_subgraph_without_robot_collision_rows():
    nlp = random_instance(0)
    r = solve(nlp, ["a[b0,0]"])
    assert r.feasible


def test_solve_without_collisions():
    nlp = random_instance(0)
    r = solve(nlp, exclude_types={"Collision"})
    assert r.feasible


# ----------------------------------------------------------------------------------------------
# crafted verdicts
# ----------------------------------------------------------------------------------------------
def test_a_reachable_pick_and_place_is_feasible_and_passes_pybullet():
    scene = scene_of(Object("b0", "block", BLOCK, "table", (-0.4, 0.15, 0.0)))  # 0.45 m in front of r0
    nlp = build_nlp(scene, PICK_PLACE)
    r = solve(nlp)
    assert r.feasible, r.summary()
    assert r.max_violation <= 10 * FEASIBILITY_TOL
    assert set(r.witness) == set(nlp.variable_names)
    assert nlp.max_violation(r.witness) <= 10 * FEASIBILITY_TOL
    rep = check_witness(nlp, r.witness)
    assert rep.ok, rep.summary()
    assert rep.n_frames >= 1 and rep.n_distances > 0
    # the placed block rests on the pad
    A = r.witness["A[b0,2]"]
    assert abs(A[0] + 0.75) <= 0.07 + 1e-6 and abs(A[1]) <= 0.07 + 1e-6
    assert abs(A[2] - (0.64 + 0.045)) < 1e-6


def test_b_block_beyond_every_arm_is_infeasible():
    scene = scene_of(Object("b0", "block", BLOCK, "table", (-1.05, 0.54, 0.0)))  # far corner
    for robot in ("r0", "r1"):
        acts = [Action("pick", robot, "b0"), Action("place", robot, "b0", "pad0")]
        nlp = build_nlp(scene, acts)
        r = solve(nlp)
        assert not r.feasible, r.summary()
        assert r.certificate and "cannot reach b0" in r.certificate
        # the solver agrees without the certificate
        r2 = solve(nlp, certify=False)
        assert not r2.feasible
    # even the pick alone is unreachable
    nlp = build_nlp(scene, [Action("pick", "r0", "b0")])
    assert not solve(nlp, certify=False).feasible


def _boxed_in_block(gap: float) -> Scene:
    """Block b0 in front of r0, two tall obstacles parallel to its long (x-normal) faces, ``gap`` m away.

    The fingers close across the block's x faces (relative grasp yaw pi/2 +- 0.1 rad), so each finger
    and the hand must pass down through a ``gap``-wide slot between the block and a 0.2 m tall obstacle.
    """
    x0, y0 = -0.4, 0.15
    off = BLOCK[0] / 2 + gap + OBSTACLE[0] / 2
    return scene_of(
        Object("b0", "block", BLOCK, "table", (x0, y0, 0.0)),
        Object("o0", "obstacle", OBSTACLE, "table", (x0 - off, y0, 0.0)),
        Object("o1", "obstacle", OBSTACLE, "table", (x0 + off, y0, 0.0)),
    )


def test_c_grasp_blocked_by_obstacles_is_infeasible():
    nlp = build_nlp(_boxed_in_block(0.01), [Action("pick", "r0", "b0")])
    r = solve(nlp)
    assert not r.feasible, r.summary()
    assert r.certificate is None  # not a reach problem
    # control 1: the same pick with wide slots is feasible and PyBullet-clean
    ok = build_nlp(_boxed_in_block(0.12), [Action("pick", "r0", "b0")])
    r_ok = solve(ok)
    assert r_ok.feasible, r_ok.summary()
    assert check_witness(ok, r_ok.witness).ok


def test_c_without_obstacle_rows_is_feasible():
    """Control 2: dropping the robot-obstacle rows makes the boxed-in pick feasible (so collision is the cause)."""
    nlp = build_nlp(_boxed_in_block(0.01), [Action("pick", "r0", "b0")])
    keep = [n for n in nlp.variable_names if not n.startswith(("A[o", "a[o"))]
    r = solve(nlp, keep)
    assert r.feasible, r.summary()


def test_d_place_onto_full_pad_is_infeasible():
    """pad0 (0.2 x 0.2) holds b1 and b2 side by side (0.03 m slot between them); b0 cannot go on it.

    Geometry: a placed centre lies within |x|, |y| <= 0.07 of the pad centre (PLACE_MARGIN_TABLE
    0.03).  b1 / b2 cover x in [-0.075, -0.015] / [0.015, 0.075], |y| <= 0.075, at the same height
    as b0.  Any b0 footprint contains a disk of radius 0.03 around its centre, so its centre would
    have to be >= 0.03 away from both rectangles, i.e. x >= 0.015 and x <= -0.015 at once.
    """
    scene = scene_of(
        Object("b0", "block", BLOCK, "table", (-0.4, 0.15, 0.0)),
        Object("b1", "block", BLOCK, "pad0", (-0.045, 0.0, 0.0)),
        Object("b2", "block", BLOCK, "pad0", (0.045, 0.0, 0.0)),
    )
    nlp = build_nlp(scene, PICK_PLACE)
    r = solve(nlp)
    assert not r.feasible, r.summary()
    assert r.certificate is None
    # control: the pick alone (and the place onto the free main table) is feasible
    r_pick = solve(build_nlp(scene, PICK_PLACE[:1]))
    assert r_pick.feasible, r_pick.summary()
    nlp_t = build_nlp(scene, [PICK_PLACE[0], Action("place", "r0", "b0", "table")])
    r_t = solve(nlp_t)
    assert r_t.feasible, r_t.summary()
    assert check_witness(nlp_t, r_t.witness).ok


def test_d_pad_with_one_centred_block_still_has_room():
    """Finding: a single 0.06 x 0.15 block at the centre of a 0.2 x 0.2 pad leaves room for another.

    The placed centre may sit at x = +-0.07, giving a 0.01 m gap (> COLLISION_MARGIN 0.005) to the
    centred block when both are aligned, so this 'full pad' is in fact feasible (and PyBullet agrees).
    """
    scene = scene_of(
        Object("b0", "block", BLOCK, "table", (-0.4, 0.15, 0.0)),
        Object("b1", "block", BLOCK, "pad0", (0.0, 0.0, 0.0)),
    )
    nlp = build_nlp(scene, PICK_PLACE)
    r = solve(nlp)
    assert r.feasible, r.summary()
    assert check_witness(nlp, r.witness).ok


def test_e_handover_between_far_apart_arms_is_infeasible():
    robots = (Robot("r0", -1.05, -0.3, 0.6, math.pi / 2), Robot("r1", 1.05, -0.3, 0.6, math.pi / 2))  # 2.1 m
    scene = scene_of(Object("b0", "block", BLOCK, "table", (-1.05, 0.15, 0.0)), robots=robots,
                     pads=(pad("pad0", 0.75, 0.0),))
    acts = [Action("pick", "r0", "b0"), Action("handover", "r0", "b0", "r1")]
    nlp = build_nlp(scene, acts)
    r = solve(nlp)
    assert not r.feasible, r.summary()
    assert r.certificate and "handover out of reach" in r.certificate
    assert not solve(nlp, certify=False).feasible
    # control: the pick alone is feasible
    assert solve(build_nlp(scene, acts[:1])).feasible


@pytest.mark.parametrize("giver", ["top", "flip"])
def test_e_handover_between_neighbouring_arms_is_feasible(giver):
    """The neighbouring-arm handover of the 0.15 m block: with top grasps on both sides it is
    infeasible (both hands above the block, forearm spheres); the receiver's side grasp solves it,
    and the witness passes PyBullet (grasp frames of link 11 under each mode, mesh distances)."""
    scene = scene_of(Object("b0", "block", BLOCK, "table", (-0.4, 0.15, 0.0)))
    top = [Action("pick", "r0", "b0"), Action("handover", "r0", "b0", "r1"), Action("place", "r1", "b0", "table")]
    assert not solve(build_nlp(scene, top)).feasible
    for receiver in ("side", "side-flip"):
        acts = [Action("pick", "r0", "b0", grasp=giver), Action("handover", "r0", "b0", "r1", grasp=receiver),
                Action("place", "r1", "b0", "table")]
        nlp = build_nlp(scene, acts)
        r = solve(nlp)
        assert r.feasible, r.summary() | {"violations": violation_report(nlp, nlp.x0)}
        rep = check_witness(nlp, r.witness)
        assert rep.ok and rep.n_frames == 2 and rep.max_frame_error < 1e-5, rep.summary()


def test_e_handover_of_a_longer_block_is_feasible_and_passes_pybullet():
    """The same handover with a 0.20 m block (grasps up to 0.16 m apart): solved, and the witness
    is collision-free in PyBullet; at 0.18 m it is still infeasible (the dataset card's numbers)."""
    acts = [Action("pick", "r0", "b0"), Action("handover", "r0", "b0", "r1"), Action("place", "r1", "b0", "table")]
    nlp = build_nlp(scene_of(Object("b0", "block", (0.06, 0.20, 0.09), "table", (-0.4, 0.15, 0.0))), acts)
    r = solve(nlp)
    assert r.feasible and check_witness(nlp, r.witness).ok
    short = build_nlp(scene_of(Object("b0", "block", (0.06, 0.18, 0.09), "table", (-0.4, 0.15, 0.0))), acts)
    assert not solve(short).feasible


# ----------------------------------------------------------------------------------------------
# random instances: every feasible verdict passes PyBullet
# ----------------------------------------------------------------------------------------------
def test_feasible_verdicts_pass_pybullet_check():
    n_feasible = 0
    for seed in range(10):
        nlp = random_instance(seed)
        r = solve(nlp)
        if r.feasible:
            n_feasible += 1
            assert nlp.max_violation(r.witness) <= 10 * FEASIBILITY_TOL
            rep = check_witness(nlp, r.witness)
            assert rep.ok, (seed, rep.summary())
        else:
            assert r.witness is None
    assert n_feasible >= 1  # (6/10 before the Kin release-upright rows of a01f78a, 1/10 after)

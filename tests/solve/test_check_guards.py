"""Negative controls of fnlp_bench.solve.check: a real feasible witness, perturbed, must give the
expected PyBullet failure (and a perturbation below the tolerances must not)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from fnlp_bench.core.actions import Action
from fnlp_bench.core.scene import Object, Robot, Scene, Table
from fnlp_bench.core.world import BulletWorld
from fnlp_bench.nlp import build_nlp
from fnlp_bench.solve import check_witness, solve
from fnlp_bench.solve.check import DISTANCE_TOL, FRAME_TOL, pybullet_check

TABLE = Table("table", 0.0, 0.0, 0.0, (2.3, 1.24, 0.1), 0.6)
ROBOTS = (Robot("r0", -0.4, -0.3, 0.6, math.pi / 2), Robot("r1", 0.4, -0.3, 0.6, math.pi / 2))
PAD = Table("pad0", -0.75, 0.0, 0.0, (0.2, 0.2, 0.04), 0.64)


@pytest.fixture(scope="module")
def solved():
    scene = Scene((TABLE, PAD), ROBOTS, (Object("b0", "block", (0.06, 0.15, 0.09), "table", (-0.4, 0.15, 0.0)),))
    scene.validate()
    nlp = build_nlp(scene, [Action("pick", "r0", "b0"), Action("place", "r0", "b0", "pad0")])
    r = solve(nlp)
    assert r.feasible, r.summary()
    rep = check_witness(nlp, r.witness)
    assert rep.ok and rep.n_frames == 1 and rep.n_distances > 0, rep.summary()
    return nlp, r.witness


def _copy(w):
    return {k: np.array(v, dtype=float) for k, v in w.items()}


def _amounts(failures, pattern):
    return [float(m.group(1)) for f in failures if (m := re.search(pattern, f))]


#: m; the placed block's bottom (on the 0.64 m pad) above the main table top (0.6 m) under the pad
PAD_CLEARANCE = 0.04


@pytest.mark.parametrize("depth", [0.01, 0.03])
def test_block_sunk_into_the_table_is_a_penetration(solved, depth):
    nlp, w = solved
    bad = _copy(w)
    bad["A[b0,2]"][2] -= PAD_CLEARANCE + depth  # the placed block sunk through the pad into the table
    rep = check_witness(nlp, bad)
    assert not rep.ok
    pen = _amounts([f for f in rep.failures if "object-table(A[b0,2])" in f and f.startswith("keyframe 2")],
                   r"penetrates by ([0-9.]+) m")
    assert pen and pen[0] == pytest.approx(depth, abs=2e-3), rep.failures
    # ... and it sank into its own support, the pad (PyBullet's depth saturates once the block is
    # through the thin pad, so only "deeper than the pad's clearance" is asserted)
    sunk = _amounts([f for f in rep.failures if "b0 sinks" in f and "support pad" in f], r"sinks ([0-9.]+) m")
    assert sunk and sunk[0] > PAD_CLEARANCE, rep.failures
    assert rep.min_distance <= -sunk[0] + 1e-9
    # a sink below the tolerance passes; the check of a subgraph without A[b0,2] does not see it
    small = _copy(w)
    small["A[b0,2]"][2] -= DISTANCE_TOL / 4
    assert check_witness(nlp, small).ok
    assert check_witness(nlp, bad, [n for n in nlp.variable_names if n != "A[b0,2]"]).ok


def test_block_sunk_into_its_own_support_is_reported(solved):
    nlp, w = solved
    bad = _copy(w)
    bad["A[b0,0]"][2] -= 0.03  # the block rests on the main table at keyframe 0
    rep = check_witness(nlp, bad)
    sunk = [f for f in rep.failures if "b0 sinks" in f and "into its support" in f]
    assert not rep.ok and sunk, rep.failures
    assert float(sunk[0].split("sinks ")[1].split(" m")[0]) == pytest.approx(0.03, abs=2e-3)


@pytest.mark.parametrize("axis,delta", [(0, 0.01), (1, -0.004), (2, 0.002), (3, 0.02)])
def test_offset_grasp_frame_is_reported_by_its_size(solved, axis, delta):
    nlp, w = solved
    bad = _copy(w)
    bad["A[b0,1]"][axis] += delta  # the held block moved off the gripper (x, y, z or yaw)
    rep = check_witness(nlp, bad)
    off = _amounts([f for f in rep.failures if "r0 grasp frame off" in f and f.endswith("A[b0,1]")],
                   r"off by ([0-9.e+-]+) for")
    assert not rep.ok and off and off[0] == pytest.approx(abs(delta), rel=1e-2), rep.failures
    assert rep.max_frame_error == pytest.approx(abs(delta), rel=1e-2)
    ok = _copy(w)
    ok["A[b0,1]"][axis] += math.copysign(FRAME_TOL / 4, delta)
    assert check_witness(nlp, ok).ok


@pytest.mark.parametrize("tilt", [0.3, 1.2])
def test_tilted_grasp_is_reported_even_when_the_block_follows_the_hand(solved, tilt):
    """Joint 6 turned by ``tilt``: the block is put exactly where PyBullet's tilted grasp frame holds
    it, so the only error is the tilt of the grasp z axis (|R[:2, 2]|), and beyond 60 degrees the
    axis no longer points down."""
    nlp, w = solved
    bad = _copy(w)
    bad["q[r0,1]"][5] += tilt
    world = BulletWorld(nlp.scene)
    try:
        world.reset()
        world.set_robot("r0", bad["q[r0,1]"])
        p, R = world.grasp_frame("r0")
    finally:
        world.close()
    a = bad["a[b0,1]"]
    bad["A[b0,1]"][:3] = p + (R * np.array([1.0, -1.0, -1.0])) @ a[:3]
    bad["A[b0,1]"][3] = math.atan2(R[1, 0], R[0, 0]) + a[3]
    tilt_err = float(np.max(np.abs(R[:2, 2])))
    assert tilt_err > 10 * FRAME_TOL
    rep = check_witness(nlp, bad)
    off = _amounts([f for f in rep.failures if "r0 grasp frame off" in f], r"off by ([0-9.e+-]+) for")
    assert off and off[0] == pytest.approx(tilt_err, rel=5e-3), rep.failures  # printed with 3 digits
    assert rep.max_frame_error == pytest.approx(tilt_err, rel=1e-4)
    down = [f for f in rep.failures if "grasp axis does not point down" in f]
    assert bool(down) == (R[2, 2] > -0.5) == (tilt > math.pi / 3)


def test_pybullet_check_maps_constraints_to_their_check(solved):
    nlp, _ = solved
    kinds = {(c.type, c.subtype): pybullet_check(c) for c in nlp.constraints}
    assert kinds[("PoseDiff", "gripper")] == "frame"
    assert kinds[("PoseDiff", "table")] == "support"
    assert all(k == "distance" for (t, _), k in kinds.items() if t == "Collision")
    assert all(k is None for (t, s), k in kinds.items() if t not in ("Collision", "PoseDiff"))

    class Unknown:
        type, subtype = "NoSuchType", ""
    assert pybullet_check(Unknown()) is None

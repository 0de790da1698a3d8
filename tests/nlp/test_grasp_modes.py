"""Grasp modes (docs/formulation.md §1, §3.3): the held object's frame ``M_m = R_G C_m`` and the
"upright under mode m" rows, checked by finite differences and against PyBullet's link 11 frame and
finger links; ``top`` reduces to the released rows bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fnlp_bench.core import geometry as geo
from fnlp_bench.core import robot as rb
from fnlp_bench.core.actions import Action
from fnlp_bench.core.sampling import instance
from fnlp_bench.core.scene import Object, Robot, Scene, Table
from fnlp_bench.core.world import BulletWorld
from fnlp_bench.nlp import build_nlp
from fnlp_bench.nlp.constraints import grasp_box
from fnlp_bench.nlp.features import GRASP_MODE_SLOTS, node_features
from fnlp_bench.nlp.initial_values import ik_top_grasp

MODES = tuple(geo.GRASP_MODES)
BASE = rb.base_transform(0.0, 0.0, 0.6, math.pi / 2)


def _kin(q):
    p, R, Jp, Jw = rb.grasp_kinematics(q[None], BASE[None])
    return p[0], R[0], Jp[0], Jw[0]


@pytest.mark.parametrize("mode", MODES)
def test_gripper_pose_and_upright_jacobians_match_finite_differences(mode):
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.uniform(rb.JOINT_LOWER, rb.JOINT_UPPER)
        rel = rng.normal(size=4) * 0.05
        p, R, Jp, Jw = _kin(q)
        _, Jq, Jr = geo.gripper_frame_pose(p, R, Jp, Jw, rel, mode)
        hu, Ju, hd, Jd = geo.upright_downward(R, Jw, mode)

        def f(qq):
            pp, RR, _, _ = _kin(qq)
            pose = geo.gripper_frame_pose_value(pp, RR, rel, mode)
            u, d = geo.upright_values(RR, mode)
            return np.concatenate([pose, u, d])

        eps = 1e-6
        num = np.stack([(f(q + eps * e) - f(q - eps * e)) / (2 * eps) for e in np.eye(7)], axis=1)
        num[3] = np.stack([geo.wrap(f(q + eps * e)[3] - f(q - eps * e)[3]) / (2 * eps) for e in np.eye(7)])
        np.testing.assert_allclose(np.vstack([Jq, Ju, Jd]), num, atol=1e-6)
        numr = np.stack([(geo.gripper_frame_pose_value(p, R, rel + eps * e, mode)
                          - geo.gripper_frame_pose_value(p, R, rel - eps * e, mode)) / (2 * eps) for e in np.eye(4)], 1)
        np.testing.assert_allclose(Jr, numr, atol=1e-8)


def test_top_mode_is_the_released_formula_bit_for_bit():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(rb.JOINT_LOWER, rb.JOINT_UPPER)
        rel = rng.normal(size=4)
        p, R, Jp, Jw = _kin(q)
        M = R * np.array([1.0, -1.0, -1.0])
        old = np.concatenate([p + M @ rel[:3], [np.arctan2(R[1, 0], R[0, 0]) + rel[3]]])
        assert np.array_equal(geo.gripper_frame_pose(p, R, Jp, Jw, rel)[0], old)
        assert np.array_equal(geo.gripper_frame_pose(p, R, Jp, Jw, rel, "flip")[0], old)
        u, d = geo.upright_values(R, "top")
        assert np.array_equal(u, R[:2, 2]) and np.array_equal(d, [R[2, 2] + 0.5])
    sx, sy, sz = 0.06, 0.15, 0.09
    lo, hi = grasp_box((sx, sy, sz))  # the released box, expression for expression
    e = max(sy / 2 - 0.02, 0.0)
    np.testing.assert_array_equal(lo, [-e, -0.005, 0.01 - sz / 2, np.pi / 2 - 0.1])
    np.testing.assert_array_equal(hi, [e, 0.005, 0.03 - sz / 2, np.pi / 2 + 0.1])


@pytest.mark.parametrize("mode", MODES)
def test_held_object_pose_is_upright_in_pybullet_and_between_the_fingers(mode):
    """IK to an upright grasp of each mode; PyBullet's link 11 frame composed with C_m Rz(psi) is
    the model's pose, upright; the fingers (links 9, 10) sit on the object's x faces."""
    size = (0.06, 0.15, 0.09)
    lo, hi = grasp_box(size, mode)
    a = 0.5 * (lo + hi)
    theta = math.pi / 2 + 0.3  # M's x axis (side grasps: the approach axis) pointing away from the robot
    obj_pose = np.array([0.1, 0.5, 0.95, theta + a[3]])
    target = obj_pose[:3] - geo.rotz(theta) @ a[:3]
    q, err = ik_top_grasp(BASE, target, theta, np.random.default_rng(0), n_starts=16, mode=mode)
    assert err < 1e-4
    scene = Scene((Table("table", 0.0, 0.0, 0.0, (2.3, 1.24, 0.1), 0.6),), (Robot("r0", 0.0, 0.0, 0.6, math.pi / 2),),
                  (Object("b0", "block", size, "table", (0.5, 0.3, 0.0)),))
    world = BulletWorld(scene)
    try:
        world.set_robot("r0", q)
        p, R = world.grasp_frame("r0")
        Ro = geo.grasp_frame_matrix(R, mode) @ geo.rotz(a[3])
        np.testing.assert_allclose(Ro[:, 2], [0, 0, 1], atol=1e-5)  # upright
        pg, Rg, _, _ = _kin(q)
        model = geo.gripper_frame_pose_value(pg, Rg, a, mode)
        np.testing.assert_allclose(model[:3], p + geo.grasp_frame_matrix(R, mode) @ a[:3], atol=2e-6)
        np.testing.assert_allclose(model[:3], obj_pose[:3], atol=1e-4)
        assert abs(geo.wrap(model[3] - np.arctan2(Ro[1, 0], Ro[0, 0]))) < 1e-5
        assert abs(geo.wrap(model[3] - obj_pose[3])) < 1e-4
        cl = world.client
        bid = world.body_ids["r0"]
        f9, f10 = (np.array(cl.getLinkState(bid, li, computeForwardKinematics=1)[4]) for li in (9, 10))
        x_obj = Ro[:, 0]
        span = f9 - f10
        assert abs(abs(span @ x_obj) - np.linalg.norm(span)) < 1e-4  # fingers close along the object's x axis
        mid = 0.5 * (f9 + f10) - obj_pose[:3]
        assert abs(mid @ x_obj) < 1e-3  # centred on the object
    finally:
        world.close()


def test_grasp_modes_reach_the_nlp_and_the_features():
    scene, acts = instance(5, grasp_modes={"pick": {"side": 1}})
    nlp = build_nlp(scene, acts)
    grasps = [c for c in nlp.constraints if c.type == "Grasp"]
    assert grasps and all(c.subtype == "side" for c in grasps)
    frames = [c.params["frame"] for c in nlp.constraints if c.type == "PoseDiff" and c.subtype == "gripper"]
    assert frames and all(f.mode == "side" for f in frames)
    z = node_features(nlp)
    for i, v in enumerate(nlp.variables):
        if v.cls == "rel_grasp":
            assert z[i, 6 + 3 + GRASP_MODE_SLOTS.index("side")] == 1.0
    assert set(GRASP_MODE_SLOTS) == set(MODES) - {geo.DEFAULT_GRASP}
    # the default draw builds exactly today's NLP (top grasps, empty Grasp subtype)
    scene, acts = instance(5)
    assert all(a.grasp == "top" for a in acts)
    nlp = build_nlp(scene, acts)
    assert all(c.subtype == "" for c in nlp.constraints if c.type == "Grasp")


def test_handover_receiver_keeps_its_mode_and_giver_releases_with_its_own():
    scene, _ = instance(0, robots=2)
    b = scene.object_names[0]
    acts = [Action("pick", "r0", b, grasp="flip"), Action("handover", "r0", b, "r1", grasp="side"),
            Action("place", "r1", b, scene.table_names[0])]
    nlp = build_nlp(scene, acts)
    kin = {c.subtype: c for c in nlp.constraints if c.type == "Kin"}
    assert kin["pick"].params["new"].mode == "flip"
    assert (kin["handover"].params["old"].mode, kin["handover"].params["new"].mode) == ("flip", "side")
    assert kin["place"].params["old"].mode == "side"

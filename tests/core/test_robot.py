"""Tests for fnlp_bench.core.robot: FK vs PyBullet, Jacobians vs finite differences, conservative
collision spheres vs PyBullet distances, and the MAX_REACH bound."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from fnlp_bench.core import robot as R

ARM = list(range(7))
FINGERS = (9, 10)


def _quat_to_matrix(qxyzw) -> np.ndarray:
    return np.array(pb.getMatrixFromQuaternion(qxyzw)).reshape(3, 3)


def _random_q(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(R.JOINT_LOWER, R.JOINT_UPPER, size=(n, 7))


@pytest.fixture(scope="module")
def sim(panda_at_random_base):
    """DIRECT client with the Panda at a random base pose; yields (client, robot, base 4x4)."""
    with panda_at_random_base(np.random.default_rng(1234)) as s:
        yield s


def _set_q(cid: int, rid: int, q: np.ndarray) -> None:
    for j in ARM:
        pb.resetJointState(rid, j, float(q[j]), physicsClientId=cid)
    for j in FINGERS:
        pb.resetJointState(rid, j, R.FINGER_OPENING, physicsClientId=cid)


# ----------------------------------------------------------------------------------------------
# Constants
# ----------------------------------------------------------------------------------------------
def test_constants() -> None:
    assert R.JOINT_LOWER.shape == (7,) and R.JOINT_UPPER.shape == (7,)
    assert np.all(R.JOINT_LOWER < R.JOINT_UPPER)
    np.testing.assert_allclose(R.JOINT_LOWER[3], -3.1416)
    np.testing.assert_allclose(R.JOINT_UPPER[5], 3.8223)
    np.testing.assert_allclose(R.HOME, [0, -0.5, 0, -2, 0, 2, -0.5])
    assert np.all((R.HOME >= R.JOINT_LOWER) & (R.HOME <= R.JOINT_UPPER))
    assert R.GRASP_LINK_INDEX == 11 and R.FINGER_OPENING == 0.04
    base = R.base_transform(0.1, 0.2, 0.3, 0.7)
    np.testing.assert_allclose(R.shoulder_point(base), [0.1, 0.2, 0.633])
    np.testing.assert_allclose(base[:3, :3].T @ base[:3, :3], np.eye(3), atol=1e-15)


def test_pybullet_joint_order_and_limits(sim) -> None:
    cid, rid, _ = sim
    assert pb.getNumJoints(rid, physicsClientId=cid) == 12
    for i in range(12):
        info = pb.getJointInfo(rid, i, physicsClientId=cid)
        assert info[1].decode() == R.JOINT_NAMES[i]
        if i < 7:
            assert info[8] == pytest.approx(R.JOINT_LOWER[i]) and info[9] == pytest.approx(R.JOINT_UPPER[i])


# ----------------------------------------------------------------------------------------------
# Forward kinematics vs PyBullet
# ----------------------------------------------------------------------------------------------
def test_link_frames_match_pybullet(sim) -> None:
    cid, rid, base = sim
    rng = np.random.default_rng(0)
    qs = _random_q(rng, 1000)
    frames = R.link_frames(qs, base)
    assert frames.shape == (1000, 12, 4, 4)
    pos_err = rot_err = 0.0
    for b, q in enumerate(qs):
        _set_q(cid, rid, q)
        states = pb.getLinkStates(rid, list(range(12)), computeForwardKinematics=1, physicsClientId=cid)
        for i, st in enumerate(states):
            pos_err = max(pos_err, float(np.abs(np.array(st[4]) - frames[b, i, :3, 3]).max()))
            rot_err = max(rot_err, float(np.abs(_quat_to_matrix(st[5]) - frames[b, i, :3, :3]).max()))
    print(f"link_frames vs PyBullet: max |dp| = {pos_err:.2e} m, max |dR| = {rot_err:.2e}")
    assert pos_err < 1e-5
    assert rot_err < 1e-5
    np.testing.assert_allclose(frames[:, :, 3], np.broadcast_to([0, 0, 0, 1], (1000, 12, 4)))


def test_single_and_batched_base() -> None:
    rng = np.random.default_rng(1)
    qs = _random_q(rng, 5)
    bases = np.stack([R.base_transform(*rng.uniform(-1, 1, 3), rng.uniform(-3, 3)) for _ in range(5)])
    batched = R.link_frames(qs, bases)
    for b in range(5):
        single = R.link_frames(qs[b], bases[b])
        assert single.shape == (1, 12, 4, 4)
        np.testing.assert_allclose(single[0], batched[b], atol=1e-14)
    p, rot, jp, jw = R.grasp_kinematics(qs[0], bases[0])
    assert p.shape == (1, 3) and rot.shape == (1, 3, 3) and jp.shape == (1, 3, 7) and jw.shape == (1, 3, 7)
    np.testing.assert_allclose(p[0], batched[0, R.GRASP_LINK_INDEX, :3, 3], atol=1e-14)
    c, j = R.sphere_centers(qs, bases)
    s = R.PANDA_SPHERES.num_spheres
    assert c.shape == (5, s, 3) and j.shape == (5, s, 3, 7)
    c2, j2 = R.sphere_centers(qs, bases, with_jacobian=False)
    assert j2 is None
    np.testing.assert_allclose(c, c2)
    # small-batch (einsum) and large-batch (GEMM) code paths agree
    qs40 = _random_q(rng, 40)
    c40, j40 = R.sphere_centers(qs40, bases[0])
    c4, j4 = R.sphere_centers(qs40[:4], bases[0])
    np.testing.assert_allclose(c40[:4], c4, atol=1e-14)
    np.testing.assert_allclose(j40[:4], j4, atol=1e-14)
    with pytest.raises(ValueError):
        R.link_frames(np.zeros(6), bases[0])


# ----------------------------------------------------------------------------------------------
# Jacobians
# ----------------------------------------------------------------------------------------------
def _skew(w: np.ndarray) -> np.ndarray:
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def test_grasp_and_sphere_jacobians_vs_finite_differences() -> None:
    rng = np.random.default_rng(2)
    base = R.base_transform(0.3, -0.4, 0.05, 2.0)
    qs = _random_q(rng, 50)
    h = 1e-6
    p, rot, jp, jw = R.grasp_kinematics(qs, base)
    c, jc = R.sphere_centers(qs, base)
    jp_fd = np.empty_like(jp)
    dr_fd = np.empty(rot.shape + (7,))
    jc_fd = np.empty_like(jc)
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        pp, rp, _, _ = R.grasp_kinematics(qs + dq, base)
        pm, rm, _, _ = R.grasp_kinematics(qs - dq, base)
        jp_fd[:, :, j] = (pp - pm) / (2 * h)
        dr_fd[..., j] = (rp - rm) / (2 * h)
        cp, _ = R.sphere_centers(qs + dq, base, with_jacobian=False)
        cm, _ = R.sphere_centers(qs - dq, base, with_jacobian=False)
        jc_fd[..., j] = (cp - cm) / (2 * h)
    dr = np.einsum("bjik,bkl->bilj", _skew(np.moveaxis(jw, 2, 1)), rot)  # dR/dq_j = skew(w_j) R
    err_p = np.abs(jp - jp_fd).max()
    err_r = np.abs(dr - dr_fd).max()
    err_c = np.abs(jc - jc_fd).max()
    print(f"FD errors: Jp {err_p:.1e}, dR/dq {err_r:.1e}, sphere J {err_c:.1e}")
    assert err_p < 1e-6 and err_r < 1e-6 and err_c < 1e-6
    # unit joint axes, base spheres never move
    np.testing.assert_allclose(np.linalg.norm(jw, axis=1), 1.0, atol=1e-12)
    assert np.all(jc[:, R.PANDA_SPHERES.link_index == -1] == 0.0)


def test_grasp_jacobian_vs_pybullet(sim) -> None:
    """Jp/Jw vs pybullet.calculateJacobian (which, for this fixed-base robot, returns base-frame rows)."""
    cid, rid, base = sim
    rng = np.random.default_rng(3)
    qs = _random_q(rng, 10)
    p, _, jp, jw = R.grasp_kinematics(qs, base)
    rot_base = base[:3, :3]
    zeros = [0.0] * 9  # 7 arm + 2 finger DoFs
    for b, q in enumerate(qs):
        _set_q(cid, rid, q)
        joint_pos = [float(v) for v in q] + [R.FINGER_OPENING] * 2
        # The grasp origin, attached to the grasp-target link (COM = link frame) and to the hand link
        # (COM 4 cm up its z).  Measured with pybullet 3.2.7: calculateJacobian's localPosition is
        # relative to the *link* frame (getLinkState[4], [5]), not the COM frame its docs mention;
        # using the COM offset gives a 3 cm/rad error for the hand link.
        for link in (R.GRASP_LINK_INDEX, R.HAND_LINK_INDEX):
            st = pb.getLinkState(rid, link, computeForwardKinematics=1, physicsClientId=cid)
            local = _quat_to_matrix(st[5]).T @ (p[b] - np.array(st[4]))
            lin, ang = pb.calculateJacobian(
                rid, link, local.tolist(), joint_pos, zeros, zeros, physicsClientId=cid
            )
            np.testing.assert_allclose(rot_base @ np.array(lin)[:, :7], jp[b], atol=1e-5)
            np.testing.assert_allclose(rot_base @ np.array(ang)[:, :7], jw[b], atol=1e-5)


# ----------------------------------------------------------------------------------------------
# Conservative spheres
# ----------------------------------------------------------------------------------------------
def test_sphere_model_shapes() -> None:
    m = R.PANDA_SPHERES
    s = m.num_spheres
    assert 25 <= s <= 45
    assert m.local_center.shape == (s, 3) and m.radius.shape == (s,) and m.link_index.shape == (s,)
    assert np.all(m.radius > 0)
    # every link with collision geometry has spheres
    assert set(m.link_index.tolist()) == {-1, 0, 1, 2, 3, 4, 5, 6, 8, 9, 10}


def _box_signed_distance(points: np.ndarray, rot: np.ndarray, pos: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Signed distance (N,) from world points to an oriented box (negative inside)."""
    local = (points - pos) @ rot
    d = np.abs(local) - half
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
    inside = np.minimum(d.max(axis=-1), 0.0)
    return outside + inside


def test_spheres_conservative_vs_pybullet(sim) -> None:
    cid, rid, base = sim
    rng = np.random.default_rng(4)
    n = 400
    qs = _random_q(rng, n)
    centers, _ = R.sphere_centers(qs, base, with_jacobian=False)
    radius = R.PANDA_SPHERES.radius
    gaps_close, gaps_all, violations, n_pen = [], [], [], 0
    for b in range(n):
        _set_q(cid, rid, qs[b])
        half = rng.uniform(0.01, 0.08, 3)
        k = rng.integers(len(radius))
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        pos = centers[b, k] + direction * (radius[k] + half.max() + rng.uniform(-0.04, 0.12))
        quat = pb.getQuaternionFromEuler(rng.uniform(-np.pi, np.pi, 3).tolist())
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=cid)
        box = pb.createMultiBody(0.0, shape, basePosition=pos.tolist(), baseOrientation=quat, physicsClientId=cid)
        pts = pb.getClosestPoints(rid, box, distance=10.0, physicsClientId=cid)
        pb.removeBody(box, physicsClientId=cid)
        d_pb = min(p[8] for p in pts)
        d_sph = float((_box_signed_distance(centers[b], _quat_to_matrix(quat), pos, half) - radius).min())
        if d_pb < 0:
            n_pen += 1
            violations.append(d_sph > 1e-4)  # PyBullet collision must be a sphere-model collision
            continue
        violations.append(d_sph > d_pb + 1e-4)
        gaps_all.append(d_pb - d_sph)
        if d_pb < 0.05:
            gaps_close.append(d_pb - d_sph)
    gaps_close_a = np.array(gaps_close)
    print(
        f"sphere model over-conservativeness: mean {np.mean(gaps_all) * 100:.2f} cm (all separated, n={len(gaps_all)}),"
        f" mean {gaps_close_a.mean() * 100:.2f} cm / max {gaps_close_a.max() * 100:.2f} cm"
        f" (PyBullet distance < 5 cm, n={len(gaps_close_a)}); penetrating cases {n_pen}"
    )
    assert not any(violations)
    assert len(gaps_close_a) >= 30
    assert gaps_close_a.mean() < 0.03


def test_spheres_cover_mesh_vertices() -> None:
    """Every collision-mesh vertex (in its link frame) lies inside a sphere of that link."""
    import os
    import xml.etree.ElementTree as ET

    root = ET.parse(R.PANDA_URDF).getroot()
    name_to_index = {"panda_link0": -1}
    name_to_index.update({R._JOINTS[n].child: i for i, n in enumerate(R.JOINT_NAMES)})
    m = R.PANDA_SPHERES
    checked = 0
    for link in root.findall("link"):
        for col in link.findall("collision"):
            fn = col.find("geometry/mesh").get("filename").replace("package://", "")
            with open(os.path.join(os.path.dirname(R.PANDA_URDF), fn)) as fh:
                v = np.array([[float(t) for t in ln.split()[1:4]] for ln in fh if ln.startswith("v ")])
            org = col.find("origin")
            if org is not None:
                rpy = [float(t) for t in org.get("rpy", "0 0 0").split()]
                xyz = [float(t) for t in org.get("xyz", "0 0 0").split()]
                v = v @ R.rpy_matrix(*rpy).T + np.array(xyz)
            sel = m.link_index == name_to_index[link.get("name")]
            d = np.linalg.norm(v[:, None, :] - m.local_center[sel][None], axis=2) - m.radius[sel][None]
            assert np.all(d.min(axis=1) <= 0.0), link.get("name")
            checked += 1
    assert checked == 11


# ----------------------------------------------------------------------------------------------
# Reach bound
# ----------------------------------------------------------------------------------------------
def test_max_reach_sound_and_tight() -> None:
    rng = np.random.default_rng(5)
    base = R.base_transform(-0.2, 0.5, 0.1, -1.0)
    qs = _random_q(rng, 10000)
    p, _, _, _ = R.grasp_kinematics(qs, base)
    dist = np.linalg.norm(p - R.shoulder_point(base), axis=1)
    print(f"MAX_REACH {R.MAX_REACH:.4f} m, max observed {dist.max():.4f} m")
    assert dist.max() <= R.MAX_REACH
    assert R.MAX_REACH - dist.max() < 0.05
    # also over the unlimited joint space (the bound does not use limits)
    qs_free = rng.uniform(-np.pi, np.pi, size=(10000, 7))
    p, _, _, _ = R.grasp_kinematics(qs_free, base)
    assert np.linalg.norm(p - R.shoulder_point(base), axis=1).max() <= R.MAX_REACH

"""Nominal initial values for every variable of a Factored-NLP.

SLSQP is a local method: its verdict depends on where it starts (``../shared/DESIGN.md`` §2,
prototype note 1).  The initial values ``x0`` of an NLP are computed once, when it is built, by replaying the
action sequence symbolically:

* objects keep their start pose until they are picked; a picked object is grasped at the middle
  of the grasp depth range, centred between the fingers, with the grasp offset along its long
  side chosen to bring the grasp point closest to the robot's shoulder;
* a place on a pad or an object puts the object's centre over the support's centre, a place on the
  main table puts it straight below where the gripper holds it, keeping its world yaw;
* a handover happens at the midpoint of the two shoulders, at shoulder height, the object's long
  axis along the line between the robots (a side grasp's end of the object turned towards its robot);
* for every acting robot, the joint angles come from a batched damped-least-squares inverse
  kinematics of the required grasp frame of the grasp mode (position, upright under the mode, yaw), started from
  several starts (the home pose with joint 1 aimed at the target, and random configurations);
  robots that neither act nor hold anything return to the home pose, holding robots keep theirs.

They are only initial values; every variable stays free in the solve.
"""

from __future__ import annotations

import numpy as np

from fnlp_bench.core import geometry as geo
from fnlp_bench.core import robot as rb
from fnlp_bench.nlp.constraints import grasp_box, pos_box
from fnlp_bench.nlp.graph import vname

def _target_rotation(theta: float, mode: str = geo.DEFAULT_GRASP) -> np.ndarray:
    """The grasp frame ``R_G`` whose mode frame ``M = R_G C_mode`` is ``Rz(theta)``: ``Rz(theta) C^T``."""
    C = geo.grasp_frame_matrix(np.eye(3), mode)
    return geo.rotz(theta) @ C.T


def ik_top_grasp(base: np.ndarray, p_target: np.ndarray, theta: float, rng: np.random.Generator,
                 n_starts: int = 8, iters: int = 80, q_prev: np.ndarray | None = None,
                 mode: str = geo.DEFAULT_GRASP) -> tuple[np.ndarray, float]:
    """Joint angles placing the grasp frame at ``p_target`` (world, m), upright under grasp ``mode``
    (top: pointing down) with mode-frame yaw ``theta``.

    Batched damped least squares over ``n_starts`` starts, joint limits enforced by clipping.
    Returns ``(q, error)`` with ``error`` = position error (m) + Frobenius distance of the rotations, of the best
    start; ``q`` is returned even when the target is out of reach (it is then the closest found).
    """
    Rt = _target_rotation(theta, mode)
    lo, hi = rb.JOINT_LOWER, rb.JOINT_UPPER
    local = np.linalg.solve(base, np.append(p_target, 1.0))[:3]
    aim = np.arctan2(local[1], local[0])
    starts = [rb.HOME.copy()]
    s0 = rb.HOME.copy()
    s0[0] = np.clip(aim, lo[0], hi[0])
    s0[6] = np.clip(geo.wrap(theta - (np.arctan2(base[1, 0], base[0, 0]) + s0[0]) + np.pi / 4 + np.pi), lo[6], hi[6])
    starts.append(s0)
    s1 = s0.copy()
    s1[6] = np.clip(geo.wrap(s0[6] + np.pi), lo[6], hi[6])
    starts.append(s1)
    if q_prev is not None:
        starts.append(np.asarray(q_prev, float).copy())
    while len(starts) < n_starts:
        starts.append(rng.uniform(lo, hi))
    q = np.clip(np.array(starts), lo, hi)
    B = len(q)
    bases = np.broadcast_to(base, (B, 4, 4))
    lam = 1e-2
    for _ in range(iters):
        p, R, Jp, Jw = rb.grasp_kinematics(q, bases)
        ep = p_target[None] - p
        # orientation error (world frame): 0.5 * sum_i R_i x Rt_i
        ew = 0.5 * np.cross(R.transpose(0, 2, 1), Rt.T[None]).sum(axis=1)
        e = np.concatenate([ep, ew], axis=1)  # (B,6)
        # the cross-product error vanishes at a 180-degree misalignment too: judge convergence by
        # the Frobenius distance of the rotations instead
        err = np.linalg.norm(ep, axis=1) + np.linalg.norm(R - Rt[None], axis=(1, 2))
        if np.min(err) < 1e-6:
            break
        J = np.concatenate([Jp, Jw], axis=1)  # (B,6,7)
        JJt = J @ J.transpose(0, 2, 1) + lam * np.eye(6)[None]
        dq = (J.transpose(0, 2, 1) @ np.linalg.solve(JJt, e[..., None]))[..., 0]
        n = np.linalg.norm(dq, axis=1, keepdims=True)
        dq *= np.minimum(1.0, 0.5 / np.maximum(n, 1e-12))
        q = np.clip(q + dq, lo, hi)
    p, R, _, _ = rb.grasp_kinematics(q, bases)
    ep = p_target[None] - p
    err = np.linalg.norm(ep, axis=1) + np.linalg.norm(R - Rt[None], axis=(1, 2))
    # prefer converged solutions closest to home
    ok = err < 1e-4
    if np.any(ok):
        cost = np.where(ok, np.linalg.norm(q - rb.HOME, axis=1), np.inf)
        i = int(np.argmin(cost))
    else:
        i = int(np.argmin(err))
    return q[i].copy(), float(err[i])


def initial_values(nlp, rng_seed: int = 0) -> dict[str, np.ndarray]:
    """Nominal value of every variable of ``nlp`` (see the module docstring)."""
    scene = nlp.scene
    rng = np.random.default_rng(rng_seed)
    robots = [r.name for r in scene.robots]
    objects = [o.name for o in scene.objects]
    shoulders = {r: rb.shoulder_point(nlp.bases[r]) for r in robots}
    q_cur = {r: rb.HOME.copy() for r in robots}
    pose_cur: dict[str, np.ndarray] = {}
    rel_cur: dict[str, np.ndarray] = {}
    for o in objects:
        obj = scene.object(o)
        pose_cur[o] = np.array(scene.object_start_world(o), dtype=float)
        rel_cur[o] = np.array([obj.start[0], obj.start[1], obj.size[2] / 2, obj.start[2]])
    x0: dict[str, np.ndarray] = {}
    ik_error: dict[str, float] = {}

    def support_pose(s: str) -> np.ndarray:
        if scene.is_table(s):
            t = scene.table(s)
            return np.array([t.x, t.y, t.top_z, t.yaw])
        return pose_cur[s]

    def grasp_rel(o: str, robot: str, pose: np.ndarray, mode: str = geo.DEFAULT_GRASP) -> np.ndarray:
        lo, hi = grasp_box(scene.object(o).size, mode)
        a = 0.5 * (lo + hi)
        if geo.grasp_family(mode) == "side":  # grasp as high as allowed (clear of the support)
            a[2] = lo[2]
            return a
        theta = pose[3] - a[3]
        u = geo.rotz(theta)[:3, 0]
        a[0] = np.clip(u @ (pose[:3] - shoulders[robot]), lo[0], hi[0])
        return a

    def gripper_target(pose: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, float]:
        theta = pose[3] - a[3]
        return pose[:3] - geo.rotz(theta) @ a[:3], theta

    def solve_ik(robot: str, pose: np.ndarray, a: np.ndarray, t: int, mode: str) -> None:
        p, theta = gripper_target(pose, a)
        q, err = ik_top_grasp(nlp.bases[robot], p, theta, rng, q_prev=q_cur[robot], mode=mode)
        q_cur[robot] = q
        ik_error[vname("q", robot, t)] = err

    def solve_ik_candidates(robot: str, cands: list[tuple[np.ndarray, np.ndarray]], t: int, mode: str) -> int:
        """IK for each (object pose, grasp rel) candidate in order; keep the first that converges."""
        best = None
        for k, (pose, a) in enumerate(cands):
            p, theta = gripper_target(pose, a)
            q, err = ik_top_grasp(nlp.bases[robot], p, theta, rng, q_prev=q_cur[robot], mode=mode)
            if best is None or err < best[1]:
                best = (q, err, k)
            if err < 1e-4:
                break
        q_cur[robot] = best[0]
        ik_error[vname("q", robot, t)] = best[1]
        return best[2]

    def record(t: int) -> None:
        for r in robots:
            x0[vname("q", r, t)] = q_cur[r].copy()
        for o in objects:
            x0[vname("A", o, t)] = pose_cur[o].copy()
            x0[vname("a", o, t)] = rel_cur[o].copy()

    record(0)
    holding = {r: None for r in robots}
    mode_cur: dict[str, str] = {}  # grasp mode of every held object
    for t, act in enumerate(nlp.actions, start=1):
        o = act.obj
        # robots that neither act nor hold anything go back home (out of the way)
        for r in robots:
            if r not in act.robots and holding[r] is None:
                q_cur[r] = rb.HOME.copy()
        if act.kind == "pick":
            mode_cur[o] = act.grasp
            a = grasp_rel(o, act.robot, pose_cur[o], act.grasp)
            lo, hi = grasp_box(scene.object(o).size, act.grasp)
            alts = [a]
            if geo.grasp_family(act.grasp) == "top":
                for ax in (0.0, lo[0], hi[0]):
                    b = a.copy()
                    b[0] = ax
                    alts.append(b)
            k = solve_ik_candidates(act.robot, [(pose_cur[o], b) for b in alts], t, act.grasp)
            rel_cur[o] = alts[k]
        elif act.kind == "place":
            obj = scene.object(o)
            S = support_pose(act.target)
            lo, hi = pos_box(scene, obj, act.target)
            if scene.is_table(act.target) and scene.table(act.target).size[0] > 0.5:
                rel = geo.inverse_compose(S, pose_cur[o])
            else:
                rel = np.zeros(4)
                rel[3] = geo.wrap(pose_cur[o][3] - S[3])
            rel[:3] = np.clip(rel[:3], lo[:3], hi[:3])
            # candidates: as above; the point of the placement region nearest to the shoulder;
            # and object yaws that give the gripper a natural yaw for this robot
            sh_local = geo.inverse_compose(S, np.append(shoulders[act.robot], 0.0))
            near = rel.copy()
            near[:2] = np.clip(sh_local[:2], lo[:2], hi[:2])
            near[:2] = 0.5 * (near[:2] + rel[:2]) if np.linalg.norm(near[:2] - rel[:2]) > 0.02 else near[:2]
            rels = [rel, near]
            for base_rel in (rel, near):
                P, _, _ = geo.compose(S, base_rel)
                d = P[:2] - shoulders[act.robot][:2]
                heading = np.arctan2(d[1], d[0])
                for off in (0.0, np.pi / 2, -np.pi / 2):
                    r2 = base_rel.copy()
                    r2[3] = geo.wrap(heading + off + rel_cur[o][3] - S[3])
                    rels.append(r2)
            cands = [(geo.compose(S, r_)[0], rel_cur[o]) for r_ in rels]
            k = solve_ik_candidates(act.robot, cands, t, mode_cur.pop(o, geo.DEFAULT_GRASP))
            pose_cur[o] = cands[k][0]
            rel_cur[o] = rels[k]
        elif act.kind == "handover":
            r, w = act.robot, act.target
            mid = 0.5 * (shoulders[r] + shoulders[w])
            d = shoulders[w] - shoulders[r]
            yaw = np.arctan2(d[1], d[0]) - np.pi / 2  # the object's +y axis points from r to w
            m_r, m_w = mode_cur.get(o, geo.DEFAULT_GRASP), act.grasp
            # a side grasp holds one end of the object: turn that end towards its robot
            if m_w == "side-flip" or (m_w not in ("side", "side-flip") and m_r == "side"):
                yaw += np.pi
            new_pose = np.array([mid[0], mid[1], mid[2], yaw])
            # keep the giver's grasp, choose the receiver's grasp offset
            solve_ik(r, new_pose, rel_cur[o], t, m_r)
            a_w = grasp_rel(o, w, new_pose, m_w)
            if (geo.grasp_family(m_w) == "top" and geo.grasp_family(m_r) == "top"
                    and abs(a_w[0] - rel_cur[o][0]) < 0.04):
                a_w[0] = -np.sign(rel_cur[o][0] or 1.0) * abs(a_w[0] if abs(a_w[0]) > 0.02 else 0.04)
                lo, hi = grasp_box(scene.object(o).size, m_w)
                a_w[0] = np.clip(a_w[0], lo[0], hi[0])
            solve_ik(w, new_pose, a_w, t, m_w)
            pose_cur[o] = new_pose
            rel_cur[o] = a_w
            mode_cur[o] = m_w
        if act.kind == "pick":
            holding[act.robot] = o
        elif act.kind == "place":
            holding[act.robot] = None
        elif act.kind == "handover":
            holding[act.robot] = None
            holding[act.target] = o
        # objects resting on a moved object: the only movable parent is the acted object, whose
        # children cannot exist (it must be clear to be picked), so nothing else moves.
        record(t)
    nlp.ik_error = ik_error
    return x0

"""Planar-yaw pose algebra and analytic signed-distance bounds, with Jacobians.

Conventions (used by every constraint of the Factored-NLP, see ``docs/formulation.md``):

* A *pose* is ``(x, y, z, yaw)``: the position of a frame origin in metres and its rotation
  ``Rz(yaw)`` about the world (or parent) z axis in radians.  Objects stay upright, so every
  object pose is of this form.
* ``compose(P, a)`` is the pose of a child whose pose relative to parent pose ``P`` is ``a``:
  ``p = p_P + Rz(yaw_P) a_xyz`` and ``yaw = yaw_P + yaw_a``.
* Yaw differences are wrapped to ``(-pi, pi]`` with ``atan2(sin d, cos d)`` before they are used
  as residuals, so a residual is zero at any ``2 pi`` multiple.

Signed distances here are *lower bounds* of the true Euclidean separation (conservative):
a sphere-box distance is exact, a box-box value is the largest separating-axis gap, which never
exceeds the true distance and is positive only when the boxes are disjoint.
"""

from __future__ import annotations

import math

import numpy as np

_S = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # d Rz / d yaw = S Rz
_AXIS_OFFSET = np.array([0.5 * np.pi * j for _ in (0, 1) for j in range(2)])  # box_box_gap_batch
_AXIS_OWNER = np.array([0, 0, 1, 1])
# shared read-only Jacobians of pose_residual (an in-place write raises instead of corrupting them)
_EYE4_RO = np.eye(4)
_EYE4_RO.setflags(write=False)
_NEG_EYE4_RO = -np.eye(4)
_NEG_EYE4_RO.setflags(write=False)


def cross_cols(W: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Column-wise cross products ``W[:, j] x v`` for a 3xN matrix ``W`` (faster than np.cross)."""
    out = np.empty_like(W)
    out[0] = W[1] * v[2] - W[2] * v[1]
    out[1] = W[2] * v[0] - W[0] * v[2]
    out[2] = W[0] * v[1] - W[1] * v[0]
    return out


def wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle (radians) to ``(-pi, pi]``."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def wrap_angle(a: float) -> float:
    """Wrap an angle (radians) to ``[-pi, pi)`` by modular arithmetic (scene start poses).

    The NLP's residuals use :func:`wrap` (``atan2``, ``(-pi, pi]``); the two differ in the last bit
    for about half of all angles, and stored features were made with this one for start poses.
    """
    return float((a + math.pi) % (2.0 * math.pi) - math.pi)


def rotz(yaw: float) -> np.ndarray:
    """3x3 rotation about z by ``yaw`` radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def compose(parent: np.ndarray, rel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Child pose from a parent pose and a relative pose, both ``(x, y, z, yaw)``.

    Returns ``(pose, d pose / d parent (4x4), d pose / d rel (4x4))``.
    """
    R = rotz(parent[3])
    rxyz = R @ rel[:3]
    pose = np.empty(4)
    pose[:3] = parent[:3] + rxyz
    pose[3] = parent[3] + rel[3]
    Jp = _EYE4_RO.copy()
    Jp[:3, 3] = _S @ rxyz
    Jr = np.zeros((4, 4))
    Jr[:3, :3] = R
    Jr[3, 3] = 1.0
    return pose, Jp, Jr


def inverse_compose(parent: np.ndarray, child: np.ndarray) -> np.ndarray:
    """Relative pose ``a`` with ``compose(parent, a) == child``."""
    R = rotz(parent[3])
    rel = np.empty(4)
    rel[:3] = R.T @ (child[:3] - parent[:3])
    rel[3] = wrap(child[3] - parent[3])
    return rel


def pose_residual(p1: np.ndarray, p2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``p1 - p2`` for poses with a wrapped yaw component; Jacobians are ``I`` and ``-I``."""
    r = p1 - p2
    r[3] = wrap(r[3])
    return r, _EYE4_RO, _NEG_EYE4_RO


_FLIP = np.array([1.0, -1.0, -1.0])

#: The grasp modes (``docs/formulation.md`` §1, §3.3): mode -> (frame family, centre of the relative yaw).
#: ``top``: gripper pointing down (today's grasp, the default); ``flip``: the same, turned by pi about
#: the vertical (relative yaw near -pi/2; it matters because joint 7 spans < 2 pi); ``side``: gripper
#: horizontal, fingers closing across the object's x faces at its +y end (approach along the
#: object's -y axis, grasp x axis pointing up); ``side-flip``: the same at the object's -y end.
GRASP_MODES: dict[str, tuple[str, float]] = {
    "top": ("top", 0.5 * np.pi), "flip": ("top", -0.5 * np.pi),
    "side": ("side", 0.5 * np.pi), "side-flip": ("side", -0.5 * np.pi),
}
DEFAULT_GRASP = "top"
#: Per frame family, the fixed rotation ``C`` of ``M = R_G C`` as a signed permutation of the
#: grasp frame's columns: ``M[:, i] = sign[i] * R_G[:, perm[i]]``.  ``top``: ``C = R_flip =
#: diag(1, -1, -1)``; ``side``: ``M = [z_G, -y_G, x_G]`` (M's x along the approach axis, z along the
#: grasp x axis, which points up: with it down, the Panda's wrist offset puts link 6 below the hand).
_GRASP_FRAMES: dict[str, tuple[tuple[int, int, int], np.ndarray]] = {
    "top": ((0, 1, 2), _FLIP),
    "side": ((2, 1, 0), np.array([1.0, -1.0, 1.0])),
}


def grasp_family(mode: str) -> str:
    """The frame family (``top`` | ``side``) of grasp ``mode``."""
    return GRASP_MODES[mode][0]


def grasp_columns(mode: str = DEFAULT_GRASP) -> tuple[int, float, int, float]:
    """``(yaw column, its sign, down column, its sign)`` of the grasp frame under ``mode``: the
    held object's yaw is the heading of ``sign * R_G[:, yaw column]`` (M's x axis), and it is upright
    when ``sign * R_G[:, down column]`` (minus M's z axis) is ``-e_z``."""
    perm, sign = _GRASP_FRAMES[GRASP_MODES[mode][0]]
    return perm[0], float(sign[0]), perm[2], float(-sign[2])


def grasp_frame_matrix(R: np.ndarray, mode: str = DEFAULT_GRASP) -> np.ndarray:
    """``M = R_G C_mode`` (3x3): the object-side frame of a grasp (upright when the grasp is)."""
    perm, sign = _GRASP_FRAMES[GRASP_MODES[mode][0]]
    if perm == (0, 1, 2):
        return R * sign  # top: R @ R_flip (today's bytes)
    return R[:, perm] * sign


def _gripper_pose(p: np.ndarray, R: np.ndarray, rel: np.ndarray, mode: str = DEFAULT_GRASP):
    """The pose part of :func:`gripper_frame_pose`: ``(pose, M, offset, M's x axis)``."""
    M = grasp_frame_matrix(R, mode)
    off = M @ rel[:3]
    pose = np.empty(4)
    pose[:3] = p + off
    xg = M[:, 0] if mode not in ("top", "flip") else R[:, 0]
    theta = np.arctan2(xg[1], xg[0])
    pose[3] = theta + rel[3]
    return pose, M, off, xg


def gripper_frame_pose_value(p: np.ndarray, R: np.ndarray, rel: np.ndarray, mode: str = DEFAULT_GRASP) -> np.ndarray:
    """:func:`gripper_frame_pose`'s pose alone (the same numbers, no Jacobians)."""
    return _gripper_pose(p, R, rel, mode)[0]


def gripper_frame_pose(p: np.ndarray, R: np.ndarray, Jp: np.ndarray, Jw: np.ndarray,
                       rel: np.ndarray, mode: str = DEFAULT_GRASP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose of an object held in a gripper under grasp ``mode``, as ``(x, y, z, yaw)`` in the world frame.

    ``p``, ``R`` are the grasp frame (world), ``Jp``/``Jw`` its 3x7 positional and angular
    Jacobians.  The object frame is ``M @ Rz(rel_yaw)`` with ``M = R @ C_mode``
    (:func:`grasp_frame_matrix`; for ``top``, ``C = R_flip = diag(1,-1,-1)``, the rotation by pi
    about the grasp x axis), at position ``p + M @ rel_xyz``.  When the grasp is upright under
    its mode (:func:`upright_values`) this frame is ``Rz(theta + rel_yaw)`` with ``theta`` the
    heading of ``M``'s x axis (for ``top``: ``atan2(R[1,0], R[0,0])``); that is the yaw reported here.

    Returns ``(pose, d pose / d q (4x7), d pose / d rel (4x4))``.
    """
    pose, M, off, xg = _gripper_pose(p, R, rel, mode)
    Jq = np.empty((4, 7))
    # d off / d q_j = w_j x off
    Jq[:3] = Jp + cross_cols(Jw, off)
    dx = cross_cols(Jw, xg)  # 3x7: d x_M / d q
    n2 = xg[0] ** 2 + xg[1] ** 2
    Jq[3] = (xg[0] * dx[1] - xg[1] * dx[0]) / max(n2, 1e-12)
    Jr = np.zeros((4, 4))
    Jr[:3, :3] = M
    Jr[3, 3] = 1.0
    return pose, Jq, Jr


def _down_axis(R: np.ndarray, mode: str) -> np.ndarray:
    """The grasp-frame axis that must point down under ``mode`` (top: ``z_G``; side: ``x_G``)."""
    if mode in ("top", "flip"):
        return R[:, 2]
    _, _, col, sign = grasp_columns(mode)
    return R[:, col] * sign


def upright_values(R: np.ndarray, mode: str = DEFAULT_GRASP) -> tuple[np.ndarray, np.ndarray]:
    """The residuals of :func:`upright_residual` and :func:`downward_residual` alone: ``(h_up (2,), h_down (1,))``."""
    zg = _down_axis(R, mode)
    return zg[:2].copy(), np.array([zg[2] + 0.5])


def upright_downward(R: np.ndarray, Jw: np.ndarray, mode: str = DEFAULT_GRASP
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`upright_residual` and :func:`downward_residual` from one cross product:
    ``(h_up (2,), J_up (2x7), h_down (1,), J_down (1x7))``."""
    hu, hd = upright_values(R, mode)
    dz = cross_cols(Jw, _down_axis(R, mode))
    return hu, dz[:2].copy(), hd, dz[2:3].copy()


def upright_residual(R: np.ndarray, Jw: np.ndarray, mode: str = DEFAULT_GRASP) -> tuple[np.ndarray, np.ndarray]:
    """Residual (2,) that vanishes when the mode's down axis (:func:`grasp_columns`; ``z_G`` for a
    top grasp) is vertical: its x, y components.

    Returns ``(h, dh/dq (2x7))``.  The direction (down, not up) is a separate inequality, see
    :func:`downward_residual`.
    """
    hu, Ju, _, _ = upright_downward(R, Jw, mode)
    return hu, Ju


def downward_residual(R: np.ndarray, Jw: np.ndarray, mode: str = DEFAULT_GRASP) -> tuple[np.ndarray, np.ndarray]:
    """Inequality ``h <= 0`` with ``h = d . e_z + 0.5``: the mode's down axis ``d`` points downward."""
    _, _, hd, Jd = upright_downward(R, Jw, mode)
    return hd, Jd


def sphere_box_distance(centers: np.ndarray, box_pose: np.ndarray, half: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance from points ``centers`` (N,3) to an upright box (exact).

    ``box_pose`` = ``(x, y, z, yaw)`` of the box centre, ``half`` its half extents (3,).
    Negative inside (minus the depth to the nearest face).  Returns ``(d (N,), dd/dcenter (N,3),
    dd/dbox_pose (N,4))``.  Subtract the sphere radius for a sphere distance.
    """
    c, s = np.cos(box_pose[3]), np.sin(box_pose[3])
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rel = centers - box_pose[:3]
    local = rel @ R  # (N,3) = R^T rel
    q = np.abs(local) - half
    outside = np.maximum(q, 0.0)
    dout = np.sqrt(np.sum(outside**2, axis=1))
    inside = np.minimum(np.max(q, axis=1), 0.0)
    d = dout + inside
    sgn = np.sign(local)
    sgn[sgn == 0] = 1.0
    g_local = np.zeros_like(local)
    is_out = dout > 1e-12
    g_local[is_out] = outside[is_out] / dout[is_out, None] * sgn[is_out]
    if np.any(~is_out):
        idx = np.nonzero(~is_out)[0]
        k = np.argmax(q[idx], axis=1)
        g_local[idx, k] = sgn[idx, k]
    g_world = g_local @ R.T
    dbox = np.empty((centers.shape[0], 4))
    dbox[:, :3] = -g_world
    # d local / d yaw = -S_local local  (local = R^T rel)
    dlocal_dyaw = np.stack([local[:, 1], -local[:, 0], np.zeros(len(local))], axis=1)
    dbox[:, 3] = np.sum(g_local * dlocal_dyaw, axis=1)
    return d, g_world, dbox


def box_box_gap(p1: np.ndarray, h1: np.ndarray, p2: np.ndarray, h2: np.ndarray
                ) -> tuple[float, np.ndarray, np.ndarray]:
    """Largest separating-axis gap between two upright boxes (a lower bound of their distance).

    ``p_i`` = ``(x, y, z, yaw)`` centre poses, ``h_i`` half extents.  Candidate axes: the four
    face normals in the xy plane and the world z axis; the gap along a unit axis ``n`` is
    ``|n . (c2 - c1)| - support_1(n) - support_2(n)``.  Returns ``(gap, dgap/dp1, dgap/dp2)``.
    """
    d = p2[:2] - p1[:2]
    best = -np.inf
    g1 = np.zeros(4)
    g2 = np.zeros(4)
    for owner, base in ((0, p1[3]), (1, p2[3])):
        for k in range(2):
            alpha = base + 0.5 * np.pi * k
            n = np.array([np.cos(alpha), np.sin(alpha)])
            nperp = np.array([-np.sin(alpha), np.cos(alpha)])
            proj = n @ d
            sproj = 1.0 if proj >= 0 else -1.0
            gap = abs(proj)
            dgap_dalpha = sproj * (nperp @ d)
            dpsi = [0.0, 0.0]
            for i, (pi, hi) in enumerate(((p1, h1), (p2, h2))):
                beta = alpha - pi[3]
                cb, sb = np.cos(beta), np.sin(beta)
                f = hi[0] * abs(cb) + hi[1] * abs(sb)
                fp = -hi[0] * np.sign(cb) * sb + hi[1] * np.sign(sb) * cb
                gap -= f
                dgap_dalpha -= fp
                dpsi[i] += fp  # explicit dependence through beta = alpha - psi_i
            if gap > best:
                best = gap
                g1 = np.zeros(4)
                g2 = np.zeros(4)
                g2[:2] = sproj * n
                g1[:2] = -sproj * n
                g1[3] = dpsi[0]
                g2[3] = dpsi[1]
                if owner == 0:
                    g1[3] += dgap_dalpha
                else:
                    g2[3] += dgap_dalpha
    dz = p2[2] - p1[2]
    gz = abs(dz) - h1[2] - h2[2]
    if gz > best:
        best = gz
        s = 1.0 if dz >= 0 else -1.0
        g1 = np.zeros(4)
        g2 = np.zeros(4)
        g1[2] = -s
        g2[2] = s
    return float(best), g1, g2


def sphere_box_min(centers: np.ndarray, radius: np.ndarray, valid: np.ndarray, box: np.ndarray,
                   half: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Row-wise ``min_s (dist(center_s, box) - radius_s)`` over valid spheres (exact, vectorised).

    ``centers`` (N,S,3) world, ``radius`` (S,), ``valid`` (N,S) bool, ``box`` (N,4) upright box
    poses ``(x, y, z, yaw)``, ``half`` (N,3) half extents.  Returns ``(d (N,), argmin sphere
    (N,), dd/dcenter of that sphere (N,3), dd/dbox (N,4))``.
    """
    # per coordinate (no (N,S,3) stacks); the same operations as the stacked form, bit for bit
    c, s = np.cos(box[:, 3]), np.sin(box[:, 3])
    cc, ss = c[:, None], s[:, None]
    rx = centers[..., 0] - box[:, None, 0]
    ry = centers[..., 1] - box[:, None, 1]
    lz = centers[..., 2] - box[:, None, 2]
    lx = cc * rx + ss * ry
    ly = -ss * rx + cc * ry
    q0 = np.abs(lx) - half[:, None, 0]
    q1 = np.abs(ly) - half[:, None, 1]
    q2 = np.abs(lz) - half[:, None, 2]
    o0, o1, o2 = np.maximum(q0, 0.0), np.maximum(q1, 0.0), np.maximum(q2, 0.0)
    dout = np.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
    inside = np.minimum(np.maximum(np.maximum(q0, q1), q2), 0.0)
    d = dout + inside - radius[None, :]
    d = np.where(valid, d, np.inf)
    i = np.argmin(d, axis=1)
    rows = np.arange(len(i))
    dmin = d[rows, i]
    loc = np.stack([lx[rows, i], ly[rows, i], lz[rows, i]], axis=1)
    qq = np.stack([q0[rows, i], q1[rows, i], q2[rows, i]], axis=1)
    out = np.stack([o0[rows, i], o1[rows, i], o2[rows, i]], axis=1)
    do = dout[rows, i]
    sgn = np.where(loc >= 0, 1.0, -1.0)
    g_local = np.zeros_like(loc)
    is_out = do > 1e-12
    g_local[is_out] = out[is_out] / do[is_out, None] * sgn[is_out]
    if np.any(~is_out):
        idx = np.nonzero(~is_out)[0]
        k = np.argmax(qq[idx], axis=1)
        g_local[idx, k] = sgn[idx, k]
    gx = c * g_local[:, 0] - s * g_local[:, 1]
    gy = s * g_local[:, 0] + c * g_local[:, 1]
    g_world = np.stack([gx, gy, g_local[:, 2]], axis=1)
    dbox = np.empty((len(i), 4))
    dbox[:, :3] = -g_world
    dbox[:, 3] = g_local[:, 0] * loc[:, 1] - g_local[:, 1] * loc[:, 0]
    return dmin, i, g_world, dbox


def box_box_gap_batch(p1: np.ndarray, h1: np.ndarray, p2: np.ndarray, h2: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`box_box_gap` over rows: ``p_i`` (N,4), ``h_i`` (N,3).

    The four planar axes (both edge directions of each box) are columns of one (N,4) array;
    each element goes through the same operations as in :func:`box_box_gap`.
    """
    N = p1.shape[0]
    d = p2[:, :2] - p1[:, :2]
    gaps = np.empty((N, 5))
    G1 = np.zeros((N, 5, 4))
    G2 = np.zeros((N, 5, 4))
    y1, y2 = p1[:, 3], p2[:, 3]
    alpha = np.stack([y1, y1, y2, y2], axis=1) + _AXIS_OFFSET  # axis angles (N,4)
    ca, sa = np.cos(alpha), np.sin(alpha)
    d0, d1 = d[:, 0:1], d[:, 1:2]
    proj = ca * d0 + sa * d1
    sproj = np.where(proj >= 0, 1.0, -1.0)
    gap = np.abs(proj)
    dgap_dalpha = sproj * (-sa * d0 + ca * d1)
    dpsi = []
    for yaw, hi in ((y1, h1), (y2, h2)):
        beta = alpha - yaw[:, None]
        cb, sb = np.cos(beta), np.sin(beta)
        hx, hy = hi[:, 0:1], hi[:, 1:2]
        gap = gap - (hx * np.abs(cb) + hy * np.abs(sb))
        fp = -hx * np.sign(cb) * sb + hy * np.sign(sb) * cb
        dgap_dalpha = dgap_dalpha - fp
        dpsi.append(fp)
    gaps[:, :4] = gap
    G2[:, :4, 0] = sproj * ca
    G2[:, :4, 1] = sproj * sa
    G1[:, :4, 0] = -sproj * ca
    G1[:, :4, 1] = -sproj * sa
    G1[:, :4, 3] = dpsi[0] + np.where(_AXIS_OWNER == 0, dgap_dalpha, 0.0)
    G2[:, :4, 3] = dpsi[1] + np.where(_AXIS_OWNER == 1, dgap_dalpha, 0.0)
    dz = p2[:, 2] - p1[:, 2]
    sz = np.where(dz >= 0, 1.0, -1.0)
    gaps[:, 4] = np.abs(dz) - h1[:, 2] - h2[:, 2]
    G1[:, 4, 2] = -sz
    G2[:, 4, 2] = sz
    best = np.argmax(gaps, axis=1)
    rows = np.arange(N)
    return gaps[rows, best], G1[rows, best], G2[rows, best]


def point_box_distance(p: np.ndarray, frame_pose: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Distance from world point ``p`` to the box ``[lo, hi]`` given in the frame ``frame_pose``."""
    R = rotz(frame_pose[3])
    local = R.T @ (p - frame_pose[:3])
    d = np.maximum(np.maximum(lo - local, local - hi), 0.0)
    return float(np.linalg.norm(d))


# planar rectangles (scene footprints) ---------------------------------------------------------
_RECT_TOL = 1e-6  #: containment tolerance of :func:`point_in_rect` (the scene's tolerance)


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def rect_corners(x: float, y: float, yaw: float, sx: float, sy: float) -> np.ndarray:
    """Corners (4, 2) of an oriented rectangle with centre (x, y), yaw and full extents sx, sy."""
    h = np.array([[sx, sy], [-sx, sy], [-sx, -sy], [sx, -sy]]) * 0.5
    return h @ _rot_z(yaw).T + np.array([x, y])


def rects_overlap(a: Sequence[float], b: Sequence[float], clearance: float = 0.0) -> bool:
    """Separating-axis test for two oriented rectangles ``(x, y, yaw, sx, sy)``.

    Returns True when the rectangles, each inflated by ``clearance / 2`` on every side,
    have overlapping interiors (touching edges do not count as overlap).
    """
    pa = rect_corners(a[0], a[1], a[2], a[3] + clearance, a[4] + clearance)
    pb = rect_corners(b[0], b[1], b[2], b[3] + clearance, b[4] + clearance)
    for yaw in (a[2], b[2]):
        for axis in _rot_z(yaw).T:
            qa, qb = pa @ axis, pb @ axis
            if qa.max() <= qb.min() + 1e-12 or qb.max() <= qa.min() + 1e-12:
                return False
    return True


def rect_circle_distance(rect: Sequence[float], cx: float, cy: float) -> float:
    """Distance from point (cx, cy) to the oriented rectangle ``(x, y, yaw, sx, sy)`` (0 inside)."""
    x, y, yaw, sx, sy = rect
    local = _rot_z(yaw).T @ np.array([cx - x, cy - y])
    d = np.maximum(np.abs(local) - np.array([sx, sy]) * 0.5, 0.0)
    return float(np.hypot(d[0], d[1]))


def point_in_rect(rect: Sequence[float], px: float, py: float, margin: float = 0.0) -> bool:
    x, y, yaw, sx, sy = rect
    local = _rot_z(yaw).T @ np.array([px - x, py - y])
    return bool(abs(local[0]) <= sx / 2 - margin + _RECT_TOL and abs(local[1]) <= sy / 2 - margin + _RECT_TOL)

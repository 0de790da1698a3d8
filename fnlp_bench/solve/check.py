"""Independent PyBullet check of a witness (a solution of a variable-induced subgraph).

The solver works with its own analytic kinematics and sphere/box distance bounds; this module
re-checks a witness with PyBullet's own machinery, which shares none of that code:

* grasp frames come from ``getLinkState(robot, 11, computeForwardKinematics=1)`` (link frame of
  ``panda_grasptarget``).  For each ``PoseDiff`` with a gripper parent in the subgraph, the held
  object's absolute pose ``A`` of the witness must equal the PyBullet grasp frame composed with the
  relative pose ``a`` under the grasp mode of the frame (``M = R_G C_mode``, position error ≤
  ``FRAME_TOL`` m), and the mode's down axis (top grasps: the grasp z axis; side grasps: minus the
  grasp x axis) must point straight down, so the held object stands upright;
* for every ``PoseDiff`` with a table or object parent in the subgraph (an object resting on its
  support), the object must not sink into that support: their PyBullet distance is
  ``≥ -DISTANCE_TOL`` m (the NLP has no collision row between an object and its own support);
* for every ``Collision`` constraint of the subgraph, PyBullet's ``getClosestPoints`` distance on
  the real meshes (robot links, boxes) must be ≥ ``-DISTANCE_TOL`` m.  As in the NLP, a robot's
  base links are not checked against the table it stands on, and hand/finger links of two robots
  are not checked against each other at their handover keyframe.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from fnlp_bench.core import geometry as geo
from fnlp_bench.nlp import BASE_LINKS, HAND_LINKS, TYPES, FactoredNLP
from fnlp_bench.core.world import BulletWorld

FRAME_TOL = 1e-4  #: m / rad (PyBullet reports single precision link states)
DISTANCE_TOL = 1e-4  #: m


@dataclass
class CheckReport:
    ok: bool
    max_frame_error: float = 0.0
    min_distance: float = np.inf
    n_frames: int = 0
    n_distances: int = 0
    failures: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        return {"ok": self.ok, "max_frame_error": self.max_frame_error,
                "min_distance": None if not np.isfinite(self.min_distance) else self.min_distance,
                "n_frames": self.n_frames, "n_distances": self.n_distances, "failures": self.failures[:5]}


def pybullet_check(c) -> str | None:
    """What this check compares for constraint ``c`` (the type's registered ``pybullet`` entry):
    ``"frame"`` (a gripper's grasp frame), ``"support"`` (a resting object vs its support),
    ``"distance"`` (mesh distance), or None."""
    return TYPES[c.type].pybullet.get(c.subtype) if c.type in TYPES else None


def _robot_link_distance(world: BulletWorld, robot: str, other: int, links: Iterable[int], max_d: float) -> float:
    c = world.client
    best = max_d
    rid = world.body_ids[robot]
    for li in links:
        pts = c.getClosestPoints(rid, other, distance=max_d, linkIndexA=li)
        if pts:
            best = min(best, min(p[8] for p in pts))
    return best


def check_witness(nlp: FactoredNLP, witness: dict[str, np.ndarray], subset: Iterable[str] | None = None,
                  world: BulletWorld | None = None) -> CheckReport:
    """Check ``witness`` on ``G[subset]`` with PyBullet (see the module docstring)."""
    names = nlp.variable_names if subset is None else list(subset)
    cons = nlp.induced_constraints(names)
    own = world is None
    if own:
        world = BulletWorld(nlp.scene)
    rep = CheckReport(ok=True)
    try:
        by_t: dict[int, list] = {}
        for c in cons:
            if pybullet_check(c):
                t = nlp.variable(c.variables[0]).t
                by_t.setdefault(t, []).append(c)
        max_d = 0.5
        for t in sorted(by_t):
            world.reset()
            apply_witness(world, nlp, witness, t, names)
            world.client.performCollisionDetection()
            for c in by_t[t]:
                if pybullet_check(c) == "frame":
                    A, a, qn = c.variables
                    robot = nlp.variable(qn).entity
                    p, R = world.grasp_frame(robot)
                    mode = c.params["frame"].mode
                    M = geo.grasp_frame_matrix(R, mode)  # R_G C_mode (top: R_G diag(1, -1, -1))
                    pos = p + M @ witness[a][:3]
                    ycol, ysign, dcol, dsign = geo.grasp_columns(mode)  # top: x_G's heading, z_G down
                    yaw = np.arctan2(ysign * R[1, ycol], ysign * R[0, ycol]) + witness[a][3]
                    down = dsign * R[:, dcol]
                    err = max(float(np.max(np.abs(pos - witness[A][:3]))), abs(float(geo.wrap(yaw - witness[A][3]))),
                              float(np.max(np.abs(down[:2]))))
                    if down[2] > -0.5:  # the mode's down axis (top: the grasp z axis) must point down
                        what = "grasp axis" if mode == geo.DEFAULT_GRASP else f"{mode} grasp's down axis"
                        rep.failures.append(f"keyframe {t}: {robot} {what} does not point down for {A}")
                    rep.n_frames += 1
                    rep.max_frame_error = max(rep.max_frame_error, err)
                    if err > FRAME_TOL:
                        rep.failures.append(f"keyframe {t}: {robot} grasp frame off by {err:.2e} for {A}")
                    continue
                if pybullet_check(c) == "support":
                    obj, sup = nlp.variable(c.variables[0]).entity, c.params["frame"].entity
                    d = world.closest_distance(obj, sup, max_d)
                    rep.n_distances += 1
                    rep.min_distance = min(rep.min_distance, d)
                    if d < -DISTANCE_TOL:
                        rep.failures.append(f"keyframe {t}: {obj} sinks {-d:.4f} m into its support {sup} in PyBullet")
                    continue
                d = _distance(nlp, world, c, max_d)
                rep.n_distances += 1
                rep.min_distance = min(rep.min_distance, d)
                if d < -DISTANCE_TOL:
                    rep.failures.append(f"keyframe {t}: {c.name} penetrates by {-d:.4f} m in PyBullet")
    finally:
        if own:
            world.close()
    rep.ok = not rep.failures
    return rep


def _distance(nlp: FactoredNLP, world: BulletWorld, c, max_d: float) -> float:
    sub = c.subtype
    ents = [nlp.variable(v).entity for v in c.variables]
    if sub in ("object-object", "robot-object"):
        return world.closest_distance(ents[0], ents[1], max_d)
    if sub == "object-table":
        return world.closest_distance(ents[0], c.params["table"], max_d)
    if sub == "robot-table":
        tab = c.params["table"]
        mask = c.params["mask"]
        if mask.all():
            return world.closest_distance(ents[0], tab, max_d)
        links = [li for li in range(-1, 12) if li not in BASE_LINKS]
        return _robot_link_distance(world, ents[0], world.body_ids[tab], links, max_d)
    if sub == "robot-robot":
        if not c.params.get("handover"):
            return world.closest_distance(ents[0], ents[1], max_d)
        cl = world.client
        best = max_d
        ra, rb_ = world.body_ids[ents[0]], world.body_ids[ents[1]]
        for la in range(-1, 12):
            for lb in range(-1, 12):
                if la in HAND_LINKS and lb in HAND_LINKS:
                    continue
                pts = cl.getClosestPoints(ra, rb_, distance=max_d, linkIndexA=la, linkIndexB=lb)
                if pts:
                    best = min(best, min(p[8] for p in pts))
        return best
    raise ValueError(sub)


def apply_witness(world: BulletWorld, nlp: FactoredNLP, witness: dict[str, np.ndarray], t: int,
                  names: Iterable[str] | None = None) -> None:
    """Pose ``world``'s robots and objects as ``witness`` has them at keyframe ``t``: its ``q`` and
    ``A`` variables of that keyframe (of ``names`` only, when given); the others stay where they are."""
    for v in (nlp.variables if names is None else [nlp.variable(n) for n in names]):
        if v.t == t and v.kind == "q":
            world.set_robot(v.entity, witness[v.name])
        elif v.t == t and v.kind == "A":
            world.set_object(v.entity, witness[v.name])

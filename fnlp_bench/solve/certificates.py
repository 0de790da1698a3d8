"""Sound infeasibility certificates of a reduced problem, checked before any solve: a violated row
over constants only (:func:`constant_rows_violation`) and the reach bounds of ``Kin`` rows
(:func:`reach_certificate`).  (An empty domain of an ``Equal`` chain is found by the reduction
itself: :attr:`fnlp_bench.solve.reduce.Reduction.infeasible_reason`.)
"""

from __future__ import annotations

import numpy as np

from fnlp_bench.core import geometry as geo
from fnlp_bench.core import robot as rb
from fnlp_bench.nlp.constraints import batched_collision_violation

#: m; the wrist point (origin of PyBullet link 6, on the joint-7 axis) sits 0.212 m from the grasp
#: point along the grasp z axis; its distance to the shoulder is at most
#: sqrt(0.316^2 + 0.0825^2) + sqrt(0.0825^2 + 0.384^2) + 0.088 (sampled maximum: 0.8073 m).
WRIST_OFFSET = 0.212
WRIST_REACH = float(np.hypot(0.316, 0.0825) + np.hypot(0.0825, 0.384) + 0.088)


def constant_rows_violation(rp, tol: float) -> str | None:
    """The first violated row over constants only (evaluated once, at the reduction), or None."""
    if not rp._const_rows:
        return None
    vals, kins = rp._values_at_zero()
    worst, rest = batched_collision_violation(rp._const_rows, vals, kins)
    # the batched collision rows are named only when violated (re-evaluated one by one)
    for c in (rp._const_rows if worst > tol else rest):
        h = c.residual(rp._args(c, vals, kins))
        if c.type == "PoseDiff":
            h = h[4:]
            ne = 2
        else:
            ne = c.n_eq
        viol = max(float(np.max(np.abs(h[:ne]))) if ne else 0.0,
                   float(np.max(h[ne:])) if len(h) > ne else 0.0)
        if viol > tol:
            return f"constant constraint violated by {viol:.3g}: {c.name}"
    return None


def reach_certificate(rp) -> str | None:
    """A violated reach bound ⇒ infeasible for certain (else None).

    For a ``Kin`` constraint with a gripper on one side and a constant support (table, or an
    object whose pose is constant in this subgraph) on the other, the grasp point ``p_G`` lies
    within ``rho`` (the largest grasp offset allowed by the bounds of the in-gripper relative
    pose) of the box of possible object centres.  Two sound bounds are used:

    * always: ``|p_G - shoulder| <= MAX_REACH`` (sum of link segment lengths);
    * when the subgraph also holds the gripper's ``PoseDiff`` at that keyframe with a top-family grasp
      mode (``top``, ``flip``: the grasp axis is vertical; not for side grasps): the wrist point ``W = p_G + 0.212 e_z`` (origin of PyBullet link 6)
      satisfies ``|W - shoulder| <= WRIST_REACH``.

    For a handover (grippers on both sides), the two shoulders can be at most
    ``2 MAX_REACH + rho_1 + rho_2`` apart.
    """
    # configurations whose grasp z axis is pinned to -e_z: a top-family grasp's upright rows (a side
    # grasp's rows pin its x axis instead, and the wrist bound does not apply to it)
    def top(frame) -> bool:
        return geo.grasp_family(frame.mode) == "top"

    upright = {c.variables[2] for c in rp.rows + rp._const_rows
               if c.type == "PoseDiff" and c.subtype == "gripper" and top(c.params["frame"])}
    for c in rp.rows + rp._const_rows:
        if c.type == "Kin" and c.params["old"].kind == "gripper" and top(c.params["old"]):
            upright.add(c.variables[c.params["old"].arg])
    const_vals = None
    for c in rp.rows:
        if c.type != "Kin":
            continue
        sides = [(c.params["old"], c.variables[0]), (c.params["new"], c.variables[1])]
        grippers = [(f, a) for f, a in sides if f.kind == "gripper"]
        others = [(f, a) for f, a in sides if f.kind != "gripper"]
        if len(grippers) == 2:
            (f1, a1), (f2, a2) = grippers
            s1 = rb.shoulder_point(rp.nlp.bases[f1.entity])
            s2 = rb.shoulder_point(rp.nlp.bases[f2.entity])
            gap = np.linalg.norm(s1 - s2) - 2 * rb.MAX_REACH - rp._rel_radius(a1) - rp._rel_radius(a2)
            if gap > 0:
                return f"handover out of reach by {gap:.3f} m: {c.name}"
            continue
        if len(grippers) != 1:
            continue
        (fg, ag), (fo, ao) = grippers[0], others[0]
        if fo.kind == "table":
            support = np.asarray(fo.pose)
        else:
            pname = c.variables[fo.arg]
            if not rp._is_constant(pname):
                continue
            if const_vals is None:
                const_vals = rp._values_at_zero()[0]
            support = const_vals[pname]
        lo, hi = rp._rel_box(ao)
        if lo is None:
            continue
        rho = rp._rel_radius(ag)
        sh = rb.shoulder_point(rp.nlp.bases[fg.entity])
        obj = c.variables[0].split("[")[1].split(",")[0]
        gap = geo.point_box_distance(sh, support, lo[:3], hi[:3]) - rb.MAX_REACH - rho
        qname = c.variables[fg.arg]
        if qname in upright:
            gap_w = geo.point_box_distance(sh - WRIST_OFFSET * np.array([0.0, 0.0, 1.0]), support, lo[:3], hi[:3]) \
                - WRIST_REACH - rho
            gap = max(gap, gap_w)
        if gap > 0:
            return f"{fg.entity} cannot reach {obj}: beyond reach by {gap:.3f} m: {c.name}"
    return None

"""``Kin(a[o,t-1], a[o,t][, old parent][, new parent])``: the mode switch of the acted object
(docs/formulation.md §3.5): its world pose just before the switch, in the old parent's frame,
equals its world pose just after, in the new one.

Subtypes by action: ``pick`` (table/object -> gripper), ``place`` (gripper -> table/object) and
``handover`` (gripper -> gripper).  4 equality rows; when the old parent is a gripper (place, the
giver of a handover) 2 more equality rows and 1 inequality: the releasing grasp is upright under its
mode (top: grasp z axis vertical, pointing down; side: grasp x axis), see ``geometry.upright_values``.
"""

from __future__ import annotations

import numpy as np

from fnlp_bench.core import geometry as geo
from fnlp_bench.nlp.constraints.base import (Constraint, ConstraintType, Frame, RobotKin, frame_compose, frame_pose,
                                            register)


def eval_kin(c: Constraint, args, composed: tuple | None = None):
    """A ``Kin`` row's residual and blocks; ``composed``: the caller's ``(old, new)`` results of
    :func:`frame_compose` when it has them already (None = compute)."""
    # variables: (a_prev, a_new, [old parent var], [new parent var])
    old: Frame = c.params["old"]
    new: Frame = c.params["new"]
    co, cn = composed if composed is not None else (None, None)
    p_old, Jo, Jro = co if co is not None else frame_compose(old, args, args[0])
    p_new, Jn, Jrn = cn if cn is not None else frame_compose(new, args, args[1])
    r = geo.pose_residual(p_new, p_old)[0]  # d r / d p_new = I, d r / d p_old = -I
    dims = [a.q.shape[0] if isinstance(a, RobotKin) else a.shape[0] for a in args]
    # the releasing gripper (place, giver of a handover) must also hold the object top-down:
    # 2 equality rows (grasp z axis vertical) + 1 inequality row (pointing down)
    grip = old.kind == "gripper"
    full = [np.zeros((7 if grip else 4, d)) for d in dims]
    blocks = [b[:4] for b in full]
    # accumulating -J / +J into zeros gives the bytes of (-I) @ J / I @ J (one nonzero product each)
    blocks[0] -= Jro
    blocks[1] += Jrn
    for k, Jk in Jo.items():
        blocks[k] -= Jk
    for k, Jk in Jn.items():
        blocks[k] += Jk
    if grip:
        kin: RobotKin = args[old.arg]
        hu, Ju, hd, Jd = geo.upright_downward(kin.R, kin.Jw, old.mode)
        r = np.concatenate([r[:4], hu, hd])
        full[old.arg][4:6] = Ju
        full[old.arg][6:] = Jd
    return r, full


def residual_kin(c: Constraint, args) -> np.ndarray:
    old: Frame = c.params["old"]
    new: Frame = c.params["new"]
    p_old = frame_pose(old, args, args[0])
    p_new = frame_pose(new, args, args[1])
    r = geo.pose_residual(p_new, p_old)[0]
    if old.kind == "gripper":
        hu, hd = geo.upright_values(args[old.arg].R, old.mode)
        r = np.concatenate([r[:4], hu, hd])
    return r


KIN = register(ConstraintType("Kin", __name__, eval_kin, residual_kin, arity=4,
                              edge_subtypes=("handover", "pick", "place"), colour="tab:green"))

"""``PoseDiff(A[o,t], a[o,t][, parent])``: an object's absolute pose is its parent frame composed with
its relative pose (docs/formulation.md §3.6).

Subtypes by parent: ``table`` (a constant frame: the constraint reads ``A`` and ``a`` only),
``object`` (a support object's ``A``) and ``gripper`` (a robot's ``q``: the grasp frame by forward
kinematics, plus 2 equality rows and 1 inequality row: the grasp is upright under its mode, e.g. for
``top`` the grasp axis vertical and pointing down).  The solver substitutes ``A`` and keeps only the gripper rows.
"""

from __future__ import annotations

import numpy as np

from fnlp_bench.core import geometry as geo
from fnlp_bench.nlp.constraints.base import (Constraint, ConstraintType, Frame, RobotKin, frame_compose, frame_pose,
                                            register)


def eval_posediff(c: Constraint, args):
    # variables: (A, a[, parent])
    frame: Frame = c.params["frame"]
    pose, Jparent, Jrel = frame_compose(frame, args, args[1])
    r, JA, Jpose = geo.pose_residual(args[0], pose)
    blocks = [JA, Jpose @ Jrel] + [None] * (len(args) - 2)
    for k, Jk in Jparent.items():
        blocks[k] = Jpose @ Jk
    if frame.kind == "gripper":
        kin: RobotKin = args[frame.arg]
        hu, Ju, hd, Jd = geo.upright_downward(kin.R, kin.Jw, frame.mode)
        r = np.concatenate([r, hu, hd])
        for i in range(len(blocks)):
            b = np.zeros((7, blocks[i].shape[1]))
            b[:4] = blocks[i]
            if i == frame.arg:
                b[4:6] = Ju
                b[6:] = Jd
            blocks[i] = b
    return r, blocks


def posediff_upright_rows(c: Constraint, kin: RobotKin) -> tuple[np.ndarray, np.ndarray]:
    """Rows 4: of a gripper ``PoseDiff`` (:func:`eval_posediff`): residual (3,) and its
    Jacobian (3x7) in the gripper's ``q`` (the rows do not depend on the other variables)."""
    hu, Ju, hd, Jd = geo.upright_downward(kin.R, kin.Jw, c.params["frame"].mode)
    J = np.empty((3, 7))
    J[:2] = Ju
    J[2:] = Jd
    return np.concatenate([hu, hd]), J


def residual_posediff(c: Constraint, args) -> np.ndarray:
    frame: Frame = c.params["frame"]
    r = geo.pose_residual(args[0], frame_pose(frame, args, args[1]))[0]
    if frame.kind == "gripper":
        hu, hd = geo.upright_values(args[frame.arg].R, frame.mode)
        r = np.concatenate([r, hu, hd])
    return r


POSEDIFF = register(ConstraintType("PoseDiff", __name__, eval_posediff, residual_posediff, arity=3,
                                   edge_subtypes=("gripper", "object", "table"), colour="tab:orange",
                                   pybullet={"gripper": "frame", "table": "support", "object": "support"}))

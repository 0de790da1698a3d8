"""What every constraint type shares: the :class:`Constraint` node, the registry of constraint
types (:class:`ConstraintType`, :data:`TYPES`), parent frames of relative poses and the robot
kinematics a constraint reads.

Each constraint type lives in its own module of this package (``ref``, ``grasp``, ``pos``,
``equal``, ``kin``, ``posediff``, ``collision``) and registers itself here with :func:`register`:
its residual, its Jacobian blocks (``evaluate``), a Jacobian-free residual where that is cheaper,
whether it is a box (the solver turns it into bounds), the width of its hyperedge in the stored
graph and the GNN's edge subtypes, and its colour in figures.  ``build_nlp``, the solver, the GNN,
the PyBullet check and the report read the registry, so a new type is one new module plus its
registration (and its math in ``docs/formulation.md`` §3).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np

from fnlp_bench.core import geometry as geo
from fnlp_bench.core import robot as rb


@dataclass(frozen=True)
class ConstraintType:
    """One constraint type.

    ``evaluate(c, args) -> (h, blocks)``: residual rows (first ``c.n_eq`` equalities ``= 0``, the rest
    ``<= 0``) and one Jacobian block per variable (None: no dependence); ``residual(c, args) -> h``:
    the same rows, bit for bit, without Jacobians (None: ``evaluate(...)[0]``).  ``box``: unary
    component bounds ``params["lo"], params["hi"]`` (the solver makes them bounds).  ``arity``: the
    width of the type's hyperedge in the stored graph (``edges/<Type>``; 1 for unary types, whose
    data enter the initial features instead).  ``edge_subtypes``: the subtypes the GNN gives a
    message network each (``messages="subtype"``).  ``colour``: in figures.  ``pybullet``: what the
    independent PyBullet check of a witness compares for this type (``fnlp_bench.solve.check``):
    ``{subtype: "frame" | "distance"}``; a type or subtype not named there is re-checked analytically only.
    """

    name: str
    module: str
    evaluate: Callable
    residual: Callable | None = None
    box: bool = False
    arity: int = 1
    edge_subtypes: tuple[str, ...] = ()
    colour: str = "0.3"
    pybullet: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def unary(self) -> bool:
        return self.arity == 1


#: every registered constraint type, in registration order (:data:`fnlp_bench.nlp.constraints.CONSTRAINT_TYPES`)
TYPES: dict[str, ConstraintType] = {}


def register(ctype: ConstraintType) -> ConstraintType:
    """Add ``ctype`` to :data:`TYPES` (each type module calls this once, at import)."""
    if ctype.name in TYPES:
        raise ValueError(f"constraint type {ctype.name!r} registered twice")
    TYPES[ctype.name] = ctype
    return ctype


def is_box(type_name: str) -> bool:
    """True for the box-shaped unary types (bounds on one variable's components)."""
    t = TYPES.get(type_name)
    return t is not None and t.box


class RobotKin(NamedTuple):
    """A robot configuration with its kinematics (computed once per evaluation; a named tuple,
    because thousands are made per solve)."""

    q: np.ndarray
    p: np.ndarray
    R: np.ndarray
    Jp: np.ndarray
    Jw: np.ndarray
    centers: np.ndarray  # (S,3)
    Jc: np.ndarray  # (S,3,7)


def robot_kin(q: np.ndarray, base: np.ndarray) -> RobotKin:
    p, R, Jp, Jw, c, Jc = rb.full_kinematics(q, base)
    return RobotKin(q, p[0], R[0], Jp[0], Jw[0], c[0], Jc[0])


def robot_kins(qs: list[np.ndarray], bases: list[np.ndarray] | np.ndarray, jacobians: bool = True
               ) -> list[RobotKin]:
    """:func:`robot_kin` for several configurations in one batched forward pass.

    ``jacobians=False`` leaves ``Jp``, ``Jw`` and ``Jc`` None (for residual-only evaluations; the
    other fields are the same numbers)."""
    if not qs:
        return []
    b = bases if isinstance(bases, np.ndarray) else np.stack(bases)  # (B, 4, 4) or a list of (4, 4)
    p, R, Jp, Jw, c, Jc = rb.full_kinematics(np.array(qs, dtype=float), b, jacobians=jacobians)
    if not jacobians:
        return [RobotKin(q, p[i], R[i], None, None, c[i], None) for i, q in enumerate(qs)]
    return [RobotKin(q, p[i], R[i], Jp[i], Jw[i], c[i], Jc[i]) for i, q in enumerate(qs)]


# ----------------------------------------------------------------------------------------------
# Parent frames of relative poses
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Frame:
    """How a parent frame of a relative pose is obtained inside a constraint.

    ``kind``: ``table`` (constant ``pose``), ``gripper`` (robot ``robot`` via FK of a ``q``
    argument) or ``object`` (an ``A`` argument).  ``arg`` is the index of that argument in the
    constraint's variable tuple (``-1`` for a table).  ``mode``: the grasp mode of a gripper frame
    (:data:`fnlp_bench.core.geometry.GRASP_MODES`; ``top`` for every other kind).
    """

    kind: str
    arg: int = -1
    pose: tuple[float, float, float, float] | None = None
    entity: str = ""
    mode: str = geo.DEFAULT_GRASP


_TABLE_FRAMES: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def table_frame_constants(pose: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(parent pose (4,), Rz(yaw) (3x3), d pose / d rel (4x4))`` of a constant table frame,
    computed once per pose exactly as :func:`geometry.compose` computes them (read-only arrays)."""
    hit = _TABLE_FRAMES.get(pose)
    if hit is None:
        P = np.asarray(pose, dtype=float)
        R = geo.rotz(P[3])
        _, _, Jr = geo.compose(P, np.zeros(4))
        for a in (P, R, Jr):
            a.setflags(write=False)
        hit = _TABLE_FRAMES[pose] = (P, R, Jr)
    return hit


def table_compose(pose: tuple, rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``geometry.compose(pose, rel)`` for a constant table frame, bit for bit: ``(pose, J_rel)``."""
    P, R, Jr = table_frame_constants(pose)
    out = np.empty(4)
    out[:3] = P[:3] + R @ rel[:3]
    out[3] = P[3] + rel[3]
    return out, Jr


def frame_compose(frame: Frame, args: list, rel: np.ndarray):
    """Pose of a child with relative pose ``rel`` in ``frame``; returns (pose, {arg: J}, J_rel)."""
    if frame.kind == "table":
        pose, Jr = table_compose(frame.pose, rel)
        return pose, {}, Jr
    if frame.kind == "object":
        pose, Jp, Jr = geo.compose(args[frame.arg], rel)
        return pose, {frame.arg: Jp}, Jr
    k: RobotKin = args[frame.arg]
    pose, Jq, Jr = geo.gripper_frame_pose(k.p, k.R, k.Jp, k.Jw, rel, frame.mode)
    return pose, {frame.arg: Jq}, Jr


def frame_pose(frame: Frame, args: list, rel: np.ndarray) -> np.ndarray:
    """:func:`frame_compose`'s pose alone."""
    if frame.kind == "table":
        return table_compose(frame.pose, rel)[0]
    if frame.kind == "object":
        return geo.compose(args[frame.arg], rel)[0]
    k: RobotKin = args[frame.arg]
    return geo.gripper_frame_pose_value(k.p, k.R, rel, frame.mode)


@dataclass(frozen=True)
class Constraint:
    """A constraint node over ``variables`` (names, in the documented order).

    ``type`` is one of :data:`CONSTRAINT_TYPES`; ``subtype`` refines it (e.g. ``robot-object``);
    ``params`` holds the constant data.  :meth:`evaluate` returns the residual (first ``n_eq``
    rows equalities ``= 0``, the rest inequalities ``<= 0``) and one Jacobian block per variable.
    """

    type: str
    variables: tuple[str, ...]
    n_eq: int
    n_ineq: int
    subtype: str = ""
    params: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def unary(self) -> bool:
        return len(self.variables) == 1

    @property
    def name(self) -> str:
        return f"{self.type}{'/' + self.subtype if self.subtype else ''}({', '.join(self.variables)})"

    # -- evaluation -------------------------------------------------------------------------
    def evaluate(self, args: list) -> tuple[np.ndarray, list[np.ndarray]]:
        """Residual and Jacobian blocks; ``args[i]`` is an array (poses) or :class:`RobotKin`."""
        return TYPES[self.type].evaluate(self, args)

    def residual(self, args: list) -> np.ndarray:
        """:meth:`evaluate`'s residual alone: the same numbers, bit for bit, without Jacobians."""
        fn = TYPES[self.type].residual
        if fn is None:
            return TYPES[self.type].evaluate(self, args)[0]
        return fn(self, args)

    def bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """For box-shaped unary constraints (Ref, Grasp, Pos): component bounds (lo, hi)."""
        if is_box(self.type):
            return np.asarray(self.params["lo"]), np.asarray(self.params["hi"])
        return None

"""``Grasp``: the relative pose of a held object in the gripper's grasp frame (docs/formulation.md §3.3).

A box on ``a[o,t]`` while ``o`` is in a gripper, one subtype per grasp mode
(:data:`fnlp_bench.core.geometry.GRASP_MODES`; ``top`` has the empty subtype of the released
data).  Top grasps (``top``, ``flip``): the grasp point at least :data:`GRASP_EDGE_MARGIN` from the
object's end faces along its long (y) side, at most :data:`GRASP_CENTER_TOL` off the
finger-closing mid-plane, the object top :data:`GRASP_DEPTH` above it.  Side grasps (``side``,
``side-flip``): the object's end face :data:`GRASP_DEPTH` behind the grasp point along the
approach axis, at most :data:`GRASP_CENTER_TOL` off the mid-plane, the grasp point at least
:data:`GRASP_SIDE_MARGIN` from the top and bottom faces.  The relative yaw within the mode's
centre (+-pi/2) +- :data:`GRASP_YAW_TOL`: the fingers close across the x faces.  8 inequality rows.
"""

from __future__ import annotations

import numpy as np

from fnlp_bench.core import geometry as geo
from fnlp_bench.nlp.constraints.base import Constraint, ConstraintType, register
from fnlp_bench.nlp.constraints.box import eval_box

GRASP_DEPTH = (0.01, 0.03)  #: m, object face (top / end) this far past the grasp point
GRASP_CENTER_TOL = 0.005  #: m, object centre off the finger-closing mid-plane
GRASP_EDGE_MARGIN = 0.02  #: m, grasp point at least this far from the faces the fingers slide along
GRASP_SIDE_MARGIN = 0.012  #: m, side grasps: grasp point this far from the top / bottom faces (finger pad half-width 0.0103 m)
GRASP_YAW_TOL = 0.1  #: rad, relative yaw within the mode's centre +- tol (fingers close across the x faces)

#: ``Grasp`` subtypes: one per grasp mode, ``""`` for ``top`` (the released data's name)
GRASP_SUBTYPES = tuple("" if m == geo.DEFAULT_GRASP else m for m in geo.GRASP_MODES)

GRASP = register(ConstraintType("Grasp", __name__, eval_box, box=True, edge_subtypes=GRASP_SUBTYPES))


def grasp_subtype(mode: str) -> str:
    """The ``Grasp`` subtype of grasp ``mode`` (``""`` for ``top``)."""
    return "" if mode == geo.DEFAULT_GRASP else mode


def grasp_mode(subtype: str) -> str:
    """Inverse of :func:`grasp_subtype`."""
    return subtype or geo.DEFAULT_GRASP


def grasp_box(size, mode: str = geo.DEFAULT_GRASP) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` of the in-gripper relative pose ``(x, y, z, yaw)`` of an object of ``size`` under grasp ``mode``."""
    sx, sy, sz = size
    family, yaw = geo.GRASP_MODES[mode]
    if family == "top":
        half_edge = max(sy / 2 - GRASP_EDGE_MARGIN, 0.0)
        lo = np.array([-half_edge, -GRASP_CENTER_TOL, GRASP_DEPTH[0] - sz / 2, np.pi / 2 - GRASP_YAW_TOL])
        hi = np.array([half_edge, GRASP_CENTER_TOL, GRASP_DEPTH[1] - sz / 2, np.pi / 2 + GRASP_YAW_TOL])
        if yaw != np.pi / 2:
            lo[3], hi[3] = yaw - GRASP_YAW_TOL, yaw + GRASP_YAW_TOL
        return lo, hi
    # side: M = [z_G, y_G, -x_G]; a_x along the approach axis (the centre ahead of the grasp point,
    # the end face GRASP_DEPTH behind it), a_y across the fingers, a_z up
    half_h = max(sz / 2 - GRASP_SIDE_MARGIN, 0.0)
    lo = np.array([sy / 2 - GRASP_DEPTH[1], -GRASP_CENTER_TOL, -half_h, yaw - GRASP_YAW_TOL])
    hi = np.array([sy / 2 - GRASP_DEPTH[0], GRASP_CENTER_TOL, half_h, yaw + GRASP_YAW_TOL])
    return lo, hi


def grasp(a_name: str, size, mode: str = geo.DEFAULT_GRASP) -> Constraint:
    lo, hi = grasp_box(size, mode)
    return Constraint("Grasp", (a_name,), 0, 8, grasp_subtype(mode), {"lo": lo, "hi": hi})

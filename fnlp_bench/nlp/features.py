"""The initial node features ``z^0`` of a Factored-NLP's variables (paper §IV-B): a one-hot
variable class and 11 geometry slots; no time index, no entity identity.
"""

from __future__ import annotations

import numpy as np

#: the non-default grasp modes, one-hot in a ``rel_grasp`` variable's geometry slots 3..5
GRASP_MODE_SLOTS = ("flip", "side", "side-flip")
VARIABLE_CLASSES = ("robot", "rel_ref", "abs", "rel_grasp", "rel_table", "rel_object")
#: one-hot class index + 11 geometry slots; see :func:`node_features`
FEATURE_DIM = len(VARIABLE_CLASSES) + 11
#: planar-geometry columns of z^0 per variable class (see :func:`node_features`):
#: class -> (column of the world x (y follows), column of cos yaw (sin follows)).  A rigid
#: motion of the whole scene in the plane moves exactly these columns.
FEATURE_SE2_COLUMNS = {
    "robot": (len(VARIABLE_CLASSES) + 0, len(VARIABLE_CLASSES) + 3),
    "rel_ref": (len(VARIABLE_CLASSES) + 0, len(VARIABLE_CLASSES) + 3),
    "rel_table": (len(VARIABLE_CLASSES) + 3, len(VARIABLE_CLASSES) + 6),
}


def node_features(nlp) -> np.ndarray:
    """Initial feature vectors ``z^0`` (n_variables, FEATURE_DIM), float32.

    ``[one-hot class (6) | geometry (11)]``; no time index or entity identity:

    * ``robot``: base pose ``(x, y, z, cos yaw, sin yaw)`` and a flag for ``Ref`` (fixed at
      home, keyframe 0 only);
    * ``rel_ref``: start pose of the object in the world ``(x, y, z, cos, sin)`` and its size;
    * ``abs``: object size ``(sx, sy, sz)``;
    * ``rel_grasp``: object size and the grasp mode, one-hot over ``flip``, ``side``, ``side-flip``
      (all zero for ``top``; what the ``Grasp`` constraint depends on);
    * ``rel_table``: object size, support top pose ``(x, y, z, cos, sin)`` and support size;
    * ``rel_object``: object size and support-object size.
    """
    z = np.zeros((len(nlp.variables), FEATURE_DIM), dtype=np.float32)
    for i, v in enumerate(nlp.variables):
        z[i, VARIABLE_CLASSES.index(v.cls)] = 1.0
        z[i, len(VARIABLE_CLASSES):] = _geometry_feature(nlp, v)
    return z


def _geometry_feature(nlp, v) -> np.ndarray:
    g = np.zeros(FEATURE_DIM - len(VARIABLE_CLASSES))
    if v.kind == "q":
        r = nlp.scene.robot(v.entity)
        g[:6] = [r.x, r.y, r.z, np.cos(r.yaw), np.sin(r.yaw), 1.0 if v.t == 0 else 0.0]
        return g
    o = nlp.scene.object(v.entity)
    if v.cls == "rel_ref":
        x, y, zz, yaw = nlp.scene.object_start_world(o.name)
        g[:8] = [x, y, zz, np.cos(yaw), np.sin(yaw), *o.size]
        return g
    g[:3] = o.size
    if v.cls == "rel_grasp":
        mode = nlp._grasp_modes[v.t][v.entity]
        if mode in GRASP_MODE_SLOTS:
            g[3 + GRASP_MODE_SLOTS.index(mode)] = 1.0
    elif v.cls == "rel_table":
        sup = nlp.scene.table(nlp.parent_of(v))
        g[3:11] = [sup.x, sup.y, sup.top_z, np.cos(sup.yaw), np.sin(sup.yaw), *sup.size]
    elif v.cls == "rel_object":
        g[3:6] = nlp.scene.object(nlp.parent_of(v)).size
    return g

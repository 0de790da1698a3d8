"""Build the keyframe Factored-NLP of a (scene, action sequence) pair: :func:`build_nlp`.

Variables per keyframe (``q``, ``A``, ``a``) and their classes, then the constraints of each type
(:mod:`fnlp_bench.nlp.constraints`): ``Ref`` / ``Grasp`` / ``Pos`` on every relative pose,
``Equal`` or ``Kin`` across every mode switch, ``PoseDiff`` per object and keyframe, and the
``Collision`` rows of every pair not in contact by design.
"""

from __future__ import annotations

import functools

from typing import Sequence

import numpy as np

from fnlp_bench.core import robot as rb
from fnlp_bench.core.actions import Action, next_grasp_modes, simulate
from fnlp_bench.core.scene import Scene
from fnlp_bench.nlp.constraints import grasp, pos, ref
from fnlp_bench.nlp.constraints.base import Constraint, Frame
from fnlp_bench.nlp.constraints.collision import BASE_LINKS, HAND_LINKS, SPHERE_LINK, sphere_mask
from fnlp_bench.nlp.graph import FactoredNLP, Variable, vname
from fnlp_bench.nlp.initial_values import initial_values


def _table_frame(scene: Scene, name: str) -> Frame:
    t = scene.table(name)
    return Frame("table", -1, (t.x, t.y, t.top_z, t.yaw), name)


def build_nlp(scene: Scene, actions: Sequence[Action], x0: bool = True, *, from_keyframe: int = 0) -> FactoredNLP:
    """Build the keyframe Factored-NLP of ``actions`` in ``scene``.

    Raises :class:`UserError` if the sequence is not symbolically valid.  With ``x0=True`` the
    solver's nominal initial values are computed (:mod:`fnlp_bench.nlp.initial_values`).
    ``from_keyframe=k`` leaves out every constraint whose newest keyframe is before ``k`` (all
    variables stay): the constraints of keyframe ``t`` depend on the states up to ``t`` and action
    ``t`` only, so this is the tail of the full NLP, for the planner's prefix index
    (:mod:`fnlp_bench.plan.conflictdb`); such a partial NLP is not solvable (needs ``x0=False``).
    """
    if from_keyframe and x0:
        raise ValueError("a partial NLP (from_keyframe > 0) has no initial values; pass x0=False")
    k0 = int(from_keyframe)
    scene.validate()
    actions = tuple(actions)
    states = simulate(scene, actions)
    T = len(actions)
    robots = [r.name for r in scene.robots]
    objects = [o.name for o in scene.objects]
    parents = [dict(s.parents) for s in states]
    bases = {r.name: rb.base_transform(r.x, r.y, r.z, r.yaw) for r in scene.robots}

    # the grasp mode of every held object at every keyframe (set by a pick / the handover's receiver)
    modes: list[dict[str, str]] = [{}]
    for act in actions:
        modes.append(next_grasp_modes(modes[-1], act))

    # when does each object leave its start mode?
    first_move = {o: T + 1 for o in objects}
    for t, act in enumerate(actions, start=1):
        if first_move[act.obj] > T:
            first_move[act.obj] = t

    variables: list[Variable] = []
    bounds: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    cons: list[Constraint] = []

    def obj_cls(o: str, t: int) -> str:
        p = parents[t][o]
        if t < first_move[o]:
            return "rel_ref"
        if scene.is_robot(p):
            return "rel_grasp"
        if scene.is_table(p):
            return "rel_table"
        return "rel_object"

    for t in range(T + 1):
        for r in robots:
            n = vname("q", r, t)
            variables.append(Variable(n, "q", 7, t, r, "robot"))
            bounds[n] = (rb.JOINT_LOWER.copy(), rb.JOINT_UPPER.copy())
        for o in objects:
            variables.append(Variable(vname("A", o, t), "A", 4, t, o, "abs"))
            variables.append(Variable(vname("a", o, t), "a", 4, t, o, obj_cls(o, t)))

    def frame_of(parent: str, t: int, args: list[str], mode: str | None = None) -> Frame:
        if scene.is_table(parent):
            return _table_frame(scene, parent)
        if scene.is_robot(parent):
            args.append(vname("q", parent, t))
            return Frame("gripper", len(args) - 1, None, parent, mode)
        args.append(vname("A", parent, t))
        return Frame("object", len(args) - 1, None, parent)

    for r in robots:
        if k0 == 0:
            cons.append(ref.home(vname("q", r, 0)))

    for o in objects:
        obj = scene.object(o)
        sx, sy, sz = obj.size
        start = np.array([obj.start[0], obj.start[1], sz / 2, obj.start[2]])
        for t in range(k0, T + 1):
            a_t = vname("a", o, t)
            cls = obj_cls(o, t)
            if cls == "rel_ref":
                cons.append(ref.start(a_t, start))
            elif cls == "rel_grasp":
                cons.append(grasp.grasp(a_t, obj.size, modes[t][o]))
            else:
                cons.append(pos.pos(a_t, scene, obj, parents[t][o], cls))
            if t >= 1:
                act = actions[t - 1]
                a_prev = vname("a", o, t - 1)
                if act.obj != o:
                    cons.append(Constraint("Equal", (a_prev, a_t), 4, 0))
                else:
                    args = [a_prev, a_t]
                    old = frame_of(parents[t - 1][o], t, args, modes[t - 1].get(o))
                    new = frame_of(parents[t][o], t, args, modes[t].get(o))
                    grip_old = old.kind == "gripper"  # + upright rows of the releasing gripper
                    cons.append(Constraint("Kin", tuple(args), 6 if grip_old else 4, 1 if grip_old else 0, act.kind,
                                           {"old": old, "new": new}))
            args = [vname("A", o, t), a_t]
            fr = frame_of(parents[t][o], t, args, modes[t].get(o))
            grip = fr.kind == "gripper"  # + 2 upright rows (eq) and 1 downward row (ineq)
            cons.append(Constraint("PoseDiff", tuple(args), 6 if grip else 4, 1 if grip else 0,
                                   fr.kind, {"frame": fr}))

    # collisions
    all_pairs, nohand_pairs, full_mask, base_mask = _sphere_sets()
    for t in range(k0, T + 1):
        act = actions[t - 1] if t >= 1 else None
        # contacts by design at keyframe t
        touching: set[frozenset[str]] = set()
        for o in objects:
            p = parents[t][o]
            touching.add(frozenset((o, p)))
            if t >= 1:
                touching.add(frozenset((o, parents[t - 1][o])))  # just picked from / released by
        for i, o1 in enumerate(objects):
            obj1 = scene.object(o1)
            for o2 in objects[i + 1:]:
                if frozenset((o1, o2)) in touching:
                    continue
                obj2 = scene.object(o2)
                cons.append(Constraint("Collision", (vname("A", o1, t), vname("A", o2, t)), 0, 1, "object-object",
                                       {"half1": np.asarray(obj1.size) / 2, "half2": np.asarray(obj2.size) / 2}))
            for tab in scene.tables:
                if frozenset((o1, tab.name)) in touching:
                    continue
                cons.append(Constraint("Collision", (vname("A", o1, t),), 0, 1, "object-table",
                                       {"half1": np.asarray(obj1.size) / 2,
                                        "box": (tab.x, tab.y, tab.top_z - tab.size[2] / 2, tab.yaw),
                                        "half2": np.asarray(tab.size) / 2, "table": tab.name}))
        for r in robots:
            rob = scene.robot(r)
            for o in objects:
                if frozenset((o, r)) in touching:
                    continue
                cons.append(Constraint("Collision", (vname("q", r, t), vname("A", o, t)), 0, 1, "robot-object",
                                       {"mask": full_mask, "half": np.asarray(scene.object(o).size) / 2}))
            for tab in scene.tables:
                on_it = abs(rob.z - tab.top_z) < 1e-6 and _point_on_table(tab, rob.x, rob.y)
                mask = base_mask if on_it else full_mask
                cons.append(Constraint("Collision", (vname("q", r, t),), 0, 1, "robot-table",
                                       {"mask": mask, "box": (tab.x, tab.y, tab.top_z - tab.size[2] / 2, tab.yaw),
                                        "half": np.asarray(tab.size) / 2, "table": tab.name}))
        for i, r1 in enumerate(robots):
            for r2 in robots[i + 1:]:
                handover = act is not None and act.kind == "handover" and {act.robot, act.target} == {r1, r2}
                cons.append(Constraint("Collision", (vname("q", r1, t), vname("q", r2, t)), 0, 1, "robot-robot",
                                       {"pairs": nohand_pairs if handover else all_pairs, "handover": handover}))

    nlp = FactoredNLP(scene, actions, variables, cons, bounds, bases)
    nlp._parents = parents
    nlp._grasp_modes = modes
    nlp._first_move = first_move
    if x0:
        nlp.x0 = initial_values(nlp)
    return nlp


@functools.lru_cache(maxsize=1)
def _sphere_sets() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The robot-robot sphere pairs (all; without hand-hand), the full sphere mask and the mask
    without the base links' spheres: constants, built once and shared read-only by every NLP."""
    n_sph = rb.PANDA_SPHERES.num_spheres
    hand = np.isin(SPHERE_LINK, HAND_LINKS)
    all_pairs = np.array([(i, j) for i in range(n_sph) for j in range(n_sph)])
    nohand_pairs = all_pairs[~(hand[all_pairs[:, 0]] & hand[all_pairs[:, 1]])]
    out = (all_pairs, nohand_pairs, np.ones(n_sph, dtype=bool), sphere_mask(SPHERE_LINK, BASE_LINKS))
    for a in out:
        a.flags.writeable = False
    return out


def _point_on_table(tab, x: float, y: float) -> bool:
    c, s = np.cos(tab.yaw), np.sin(tab.yaw)
    lx = c * (x - tab.x) + s * (y - tab.y)
    ly = -s * (x - tab.x) + c * (y - tab.y)
    return abs(lx) <= tab.size[0] / 2 + 1e-9 and abs(ly) <= tab.size[1] / 2 + 1e-9

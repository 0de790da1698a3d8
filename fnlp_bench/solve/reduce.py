"""The reduction of ``G[subset]`` to the solver's problem (module docstring of
:mod:`fnlp_bench.solve.slsqp`, steps 1-4): :class:`Reduction`, in named steps, and the value map
from the free vector back to every variable of the subgraph (:meth:`Reduction.values`).

The steps, in order: unary box constraints become bounds (:meth:`Reduction._unary_bounds`);
``Equal`` chains are merged with the intersection of their bounds (:meth:`_merge_equal_chains`);
each class gets free slots for its non-fixed components, and each ``A`` defined by a
``PoseDiff`` is substituted (:meth:`_free_slots`, :meth:`_definition_order`); rows over constants
only are set apart and robot rows against boxes beyond the arm's envelope dropped
(:meth:`_split_rows`, :meth:`_prune_far_rows`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np

from fnlp_bench.core import geometry as geo
from fnlp_bench.core import robot as rb
from fnlp_bench.nlp import COLLISION_MARGIN, Constraint, FactoredNLP, RobotKin, robot_kins
from fnlp_bench.nlp.constraints import is_box, table_frame_constants

#: m; every collision sphere of a Panda lies within this distance of its shoulder point (max over
#: 200k uniform random configurations: 0.983 m, plus 5 cm).  Robot rows against constant boxes
#: farther away than this can never be active and are dropped from the solver's problem.
SPHERE_ENVELOPE = 1.03


@dataclass
class _VarMap:
    """How a variable's value is obtained from the free vector."""

    kind: str  # 'q' | 'a' | 'A' | 'A-def'
    const: np.ndarray  # value of fixed components
    idx: np.ndarray  # free index per component, -1 if fixed
    define: Constraint | None = None  # PoseDiff that defines an A
    constant: bool = False  # no free component ('q', 'a', 'A'; an 'A-def' is constant when its inputs are)


def _nlp_cache(nlp: FactoredNLP, name: str) -> dict:
    """A per-NLP memo (lives as long as the NLP) for quantities that depend on the NLP alone."""
    caches = nlp.__dict__.setdefault("_solver_caches", {})
    return caches.setdefault(name, {})


def _default_bounds(nlp: FactoredNLP) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per variable: its NLP bounds, else (-inf, inf), as read-only arrays (memoised per NLP)."""
    memo = _nlp_cache(nlp, "default_bounds")
    if not memo:
        for v in nlp.variables:
            if v.name in nlp.bounds:
                lo, hi = (np.array(b, dtype=float) for b in nlp.bounds[v.name])
            else:
                lo, hi = np.full(v.dim, -np.inf), np.full(v.dim, np.inf)
            memo[v.name] = (_ro(lo), _ro(hi))
    return memo


def _ro(a: np.ndarray) -> np.ndarray:
    """``a``, made read-only (shared between evaluations: an in-place write would raise)."""
    a.setflags(write=False)
    return a


class Reduction:
    """The solver-side variables of ``G[subset]``: free slots with bounds, the map back to every
    variable, and the rows that remain (see the module docstring)."""

    def __init__(self, nlp: FactoredNLP, subset: Iterable[str], exclude_types: Iterable[str] = ()):
        self.nlp = nlp
        self.subset = sorted(set(subset), key=lambda n: nlp._index[n])
        S = set(self.subset)
        ex = set(exclude_types)
        self.constraints = [c for c in nlp.induced_constraints(S) if c.type not in ex]
        self.maps: dict[str, _VarMap] = {}
        vb, equal, posediff, kept = self._unary_bounds()
        find, cls_b = self._merge_equal_chains(vb, equal)
        self._free_slots(find, cls_b, posediff)
        self.kept = kept
        self._order = self._definition_order()
        self._plan: dict | None = None  # see values()
        self._zero: tuple[dict, dict] | None = None  # see _values_at_zero()
        self._gripper_poses: dict[tuple[str, str], tuple] = {}  # of the latest values() with Jacobians
        self._const_jacs: dict[str, np.ndarray] | None = None
        self._split_rows(kept)

    def _unary_bounds(self):
        """Step 1: the bounds of every variable from its box constraints; the ``Equal`` pairs, the
        defining ``PoseDiff`` of each ``A`` and the constraints that stay rows."""
        nlp = self.nlp
        # --- unary bounds per variable ------------------------------------------------------
        # (the arrays are shared read-only defaults: every update below makes a new array)
        dflt = _default_bounds(nlp)
        vb: dict[str, list[np.ndarray]] = {n: list(dflt[n]) for n in self.subset}
        equal: list[tuple[str, str]] = []
        posediff: dict[str, Constraint] = {}
        kept: list[Constraint] = []
        for c in self.constraints:
            if is_box(c.type):
                lo, hi = c.bounds()
                b = vb[c.variables[0]]
                b[0] = np.maximum(b[0], lo)
                b[1] = np.minimum(b[1], hi)
            elif c.type == "Equal":
                equal.append(c.variables)
            elif c.type == "PoseDiff":
                posediff[c.variables[0]] = c
                if c.subtype == "gripper":
                    kept.append(c)  # its upright/downward rows stay
            else:
                kept.append(c)
        return vb, equal, posediff, kept

    def _merge_equal_chains(self, vb, equal):
        """Step 2: union-find over the ``Equal`` chains, each class with the intersection of its
        members' bounds; an empty intersection sets :attr:`infeasible_reason`."""
        # --- union-find over Equal chains ---------------------------------------------------
        parent = {n: n for n in self.subset}

        def find(x):
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for u, v in equal:
            ru, rv = find(u), find(v)
            if ru != rv:
                parent[rv] = ru
        cls_b: dict[str, list[np.ndarray]] = {}
        for n in self.subset:
            r = find(n)
            if r not in cls_b:
                cls_b[r] = [vb[n][0].copy(), vb[n][1].copy()]
            else:
                cls_b[r][0] = np.maximum(cls_b[r][0], vb[n][0])
                cls_b[r][1] = np.minimum(cls_b[r][1], vb[n][1])
        self.infeasible_reason: str | None = None
        if cls_b:
            los = np.concatenate([b[0] for b in cls_b.values()])
            his = np.concatenate([b[1] for b in cls_b.values()])
            if np.any(los > his + 1e-9):  # name the last such class, as a class-by-class scan would
                for r, (lo, hi) in cls_b.items():
                    if np.any(lo > hi + 1e-9):
                        self.infeasible_reason = f"empty domain for {r} (bounds of an Equal chain conflict)"
        return find, cls_b

    def _free_slots(self, find, cls_b, posediff) -> None:
        """Step 3: free slots (with bounds) for the non-fixed components of each class; an ``A``
        with a defining ``PoseDiff`` gets none (it is substituted)."""
        nlp = self.nlp
        lower: list[float] = []
        upper: list[float] = []

        def new_slots(n, lo, hi):
            start = len(lower)
            lower.extend(lo)
            upper.extend(hi)
            return np.arange(start, start + n)

        # --- free slots ---------------------------------------------------------------------
        rep_map: dict[str, _VarMap] = {}
        for n in self.subset:
            v = nlp.variable(n)
            if v.kind == "A" and n in posediff:
                self.maps[n] = _VarMap("A-def", np.zeros(4), np.full(4, -1), posediff[n])
                continue
            r = find(n)
            if r in rep_map:
                self.maps[n] = rep_map[r]
                continue
            lo, hi = cls_b[r]
            fixed = (lo == hi) | (np.abs(lo - hi) <= 1e-12)  # np.isclose(lo, hi, rtol=0, atol=1e-12)
            idx = np.full(v.dim, -1)
            free = np.nonzero(~fixed)[0]
            if len(free):
                idx[free] = new_slots(len(free), lo[free], hi[free])
            const = np.where(fixed, lo, 0.0)
            m = _VarMap(v.kind, const, idx, constant=not len(free))
            rep_map[r] = m
            self.maps[n] = m
        self.n_free = len(lower)
        self._q_names = [n for n in self.subset if self.maps[n].kind == "q"]
        self._q_bases = [nlp.bases[nlp.variable(n).entity] for n in self._q_names]
        self.lower = np.array(lower, dtype=float)
        self.upper = np.array(upper, dtype=float)

    def _definition_order(self) -> list[str]:
        """Variables in an order where every defined ``A``'s inputs come first (supports first)."""
        # order for defined A's (supports first)
        order: list[str] = []
        seen: set[str] = set()

        def visit(n):
            if n in seen:
                return
            seen.add(n)
            m = self.maps[n]
            if m.kind == "A-def":
                for u in m.define.variables[1:]:
                    visit(u)
            order.append(n)

        for n in self.subset:
            visit(n)
        return order

    def _split_rows(self, kept: list[Constraint]) -> None:
        """Step 4: rows over constants only are checked once (:attr:`_const_rows`); the others are
        the solver's rows, less those beyond the arm's envelope (:meth:`_prune_far_rows`)."""
        self.rows: list[Constraint] = []
        self.n_eq = 0
        self.n_in = 0
        self._const_memo: dict[str, bool] = {}
        const_vars = {n for n in self.subset if self._is_constant(n)}
        self._const_vars = const_vars
        self._const_rows: list[Constraint] = []
        for c in kept:
            if const_vars.issuperset(c.variables):
                self._const_rows.append(c)
            else:
                self.rows.append(c)
        self.n_pruned = 0
        if self.rows:
            self._prune_far_rows(const_vars)
        for c in self.rows:
            ne, ni = self._row_counts(c)
            self.n_eq += ne
            self.n_in += ni
        self._cache_key: bytes | None = None
        self._cache_val = None
        self._hcache_key: bytes | None = None
        self._hcache_val = None

    def _prune_far_rows(self, const_vars: set[str]) -> None:
        """Drop robot rows against constant boxes beyond the robot's sphere envelope (never active)."""
        need = [c for c in self.rows if c.type == "Collision" and c.subtype in ("robot-object", "robot-table")]
        if not need:
            return
        vals, _ = self._values_at_zero()
        shoulders: dict[str, np.ndarray] = {}
        far_cache = _nlp_cache(self.nlp, "shoulder_box_distance")  # the same numbers for every subgraph
        keep = []
        for c in self.rows:
            if c.type == "Collision" and c.subtype in ("robot-object", "robot-table"):
                if c.subtype == "robot-object":
                    if c.variables[1] not in const_vars:
                        keep.append(c)
                        continue
                    box = vals[c.variables[1]]
                else:
                    box = np.asarray(c.params["box"])
                half = np.asarray(c.params["half"])
                ent = self.nlp.variable(c.variables[0]).entity
                sh = shoulders.get(ent)
                if sh is None:
                    sh = shoulders[ent] = rb.shoulder_point(self.nlp.bases[ent])
                key = (ent, np.asarray(box, dtype=float).tobytes(), half.tobytes())
                d = far_cache.get(key)
                if d is None:
                    d = far_cache[key] = geo.point_box_distance(sh, box, -half, half)
                if d > SPHERE_ENVELOPE + COLLISION_MARGIN:
                    self.n_pruned += 1
                    continue
            keep.append(c)
        self.rows = keep

    def _is_constant(self, n: str) -> bool:
        hit = self._const_memo.get(n)
        if hit is None:
            m = self.maps[n]
            if m.kind != "A-def":
                hit = m.constant
            else:
                hit = all(self._is_constant(u) for u in m.define.variables[1:])
            self._const_memo[n] = hit
        return hit

    @staticmethod
    def _row_counts(c: Constraint) -> tuple[int, int]:
        if c.type == "PoseDiff":  # gripper: only the upright rows remain
            return 2, 1
        return c.n_eq, c.n_ineq

    def values(self, x: np.ndarray, with_jac: bool = True):
        """Values of every subgraph variable (and d value / d x, dense) at free vector ``x``, and the
        kinematics of every configuration: ``(vals, jacs, kins)``.

        Constant variables (no free component, and ``A``'s defined from constants only), the
        kinematics of constant configurations, and every Jacobian that does not depend on ``x``
        (of the constants: zero; of the free components: a selection; of table-framed ``A``'s:
        ``J_rel`` times a selection) are computed once (:meth:`_build_plan`, Jacobians on the first
        call that asks for them) and shared, read-only, by every later call.  They come from the
        same map run on a plan without constants, so the numbers are those of a from-scratch
        evaluation, bit for bit.
        """
        plan = self._plan
        if plan is None:
            plan = self._plan = self._build_plan()
        cj = None
        if with_jac:
            cj = self._const_jacs if self._const_jacs is not None else self._build_jac_plan()
        return self._map(plan, x, with_jac, cj, kin_jacobians=with_jac)

    def _map(self, plan: dict, x: np.ndarray, with_jac: bool, cj: dict | None, kin_jacobians: bool):
        """The one value map: ``plan`` (:meth:`_make_plan`) applied to ``x``.  ``cj``: the constant
        Jacobians (None: form every Jacobian here, as for a plan without constants)."""
        vals: dict[str, np.ndarray] = {}
        jacs: dict[str, np.ndarray] = {}
        gposes: dict[tuple[str, str], tuple] = {}
        self._gripper_poses = gposes
        n = self.n_free
        for name, cval, const, pos, src in plan["direct"]:
            if cval is not None:
                vals[name] = cval
            else:
                val = const.copy()
                val[pos] = x[src]
                vals[name] = val
            if with_jac:
                if cj is not None:
                    jacs[name] = cj[name]
                else:  # the selection of the free components
                    D = np.zeros((len(vals[name]), n))
                    D[pos, src] = 1.0
                    jacs[name] = D
        fq = plan["free_q"]
        free_k = dict(zip(fq, robot_kins([vals[q] for q in fq], plan["free_q_bases"], jacobians=kin_jacobians)))
        ck = plan["const_kins"]
        kins: dict[str, RobotKin] = {q: ck[q] if q in ck else free_k[q] for q in self._q_names}
        for name, cval, kind, a_name, par, P, R in plan["adef"]:
            if cval is not None:
                vals[name] = cval
                if with_jac:
                    jacs[name] = cj[name]
                continue
            a = vals[a_name]
            if kind == "table":  # par: the table frame's J_rel
                pose = np.empty(4)
                pose[:3] = P[:3] + R @ a[:3]
                pose[3] = P[3] + a[3]
                vals[name] = pose
                if with_jac:
                    jacs[name] = cj[name] if cj is not None else par @ jacs[a_name]
                continue
            if not with_jac:
                if kind == "object":
                    vals[name] = geo.compose(vals[par], a)[0]
                else:
                    k = kins[par]
                    vals[name] = geo.gripper_frame_pose_value(k.p, k.R, a, P)
                continue
            if kind == "object":
                pose, Jp_, Jr = geo.compose(vals[par], a)
            else:
                k = kins[par]
                pose, Jp_, Jr = geo.gripper_frame_pose(k.p, k.R, k.Jp, k.Jw, a, P)
                gposes[(par, a_name)] = (pose, Jp_, Jr)  # Kin rows at this keyframe reuse it
            vals[name] = pose
            D = Jr @ jacs[a_name]
            jacs[name] = D + Jp_ @ jacs[par]
        return vals, jacs, kins

    def _values_at_zero(self) -> tuple[dict, dict]:
        """``values(0)`` without Jacobians, ``(vals, kins)``: what the constant checks read (once)."""
        if self._zero is None:
            vals, _, kins = self.values(np.zeros(self.n_free), with_jac=False)
            self._zero = (vals, kins)
        return self._zero

    def _make_plan(self, vals: dict | None, kins: dict | None) -> dict:
        """What :meth:`_map` walks: per variable, its constant value (from ``vals``, for the
        constant variables) or how to read it from ``x``; with ``vals=None`` nothing is constant."""
        const = self._const_vars if vals is not None else set()
        direct, adef = [], []
        for name in self._order:
            m = self.maps[name]
            if m.kind == "A-def":
                continue
            free = m.idx >= 0
            if name in const:
                direct.append((name, _ro(vals[name]), None, None, None))
            else:
                direct.append((name, None, m.const, np.nonzero(free)[0], m.idx[free]))
        for name in self._order:
            m = self.maps[name]
            if m.kind != "A-def":
                continue
            if name in const:
                adef.append((name, _ro(vals[name]), None, None, None, None, None))
                continue
            c = m.define
            frame = c.params["frame"]
            if frame.kind == "table":
                P, R, Jr = table_frame_constants(frame.pose)
                adef.append((name, None, "table", c.variables[1], Jr, P, R))
            else:
                adef.append((name, None, frame.kind, c.variables[1], c.variables[frame.arg], frame.mode, None))  # P: grasp mode
        qn = self._q_names
        # robot_kins is batch-invariant below 32 configurations (_spheres_from_frames switches
        # algorithm at 32): split off the constant ones only then
        cq = [q for q in qn if q in const] if len(qn) < 32 else []
        free_q = [q for q in qn if q not in cq]
        bases = dict(zip(qn, self._q_bases))
        return {"direct": direct, "adef": adef, "const_kins": {q: kins[q] for q in cq},
                "free_q": free_q, "free_q_bases": np.array([bases[q] for q in free_q]).reshape(-1, 4, 4)}

    def _build_plan(self) -> dict:
        """What :meth:`values` precomputes: the constants, from one from-scratch evaluation (with
        the kinematics' Jacobians, which the constant configurations' later uses need)."""
        vals, _, kins = self._map(self._make_plan(None, None), np.zeros(self.n_free), False, None,
                                  kin_jacobians=True)
        return self._make_plan(vals, kins)

    def _build_jac_plan(self) -> dict[str, np.ndarray]:
        """The Jacobians that do not depend on ``x``, from one from-scratch evaluation."""
        _, jacs, _ = self._map(self._make_plan(None, None), np.zeros(self.n_free), True, None, kin_jacobians=True)
        keep: dict[str, np.ndarray] = {}
        for name, *_ in self._plan["direct"]:
            keep[name] = _ro(jacs[name])
        for name, cval, kind, *_ in self._plan["adef"]:
            if cval is not None or kind == "table":
                keep[name] = _ro(jacs[name])
        self._const_jacs = keep
        return keep

    def x_from_values(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """Free vector from per-variable values (missing values: midpoint of bounds / zero)."""
        x = np.zeros(self.n_free)
        for name in self.subset:
            m = self.maps[name]
            if m.kind == "A-def" or name not in values:
                continue
            free = m.idx >= 0
            x[m.idx[free]] = np.asarray(values[name])[free]
        return self.clip(x)

    def clip(self, x: np.ndarray) -> np.ndarray:
        lo = np.where(np.isfinite(self.lower), self.lower, -1e9)
        hi = np.where(np.isfinite(self.upper), self.upper, 1e9)
        return np.clip(x, lo, hi)

    def _rel_box(self, name: str):
        m = self.maps[name]
        lo = m.const.copy()
        hi = m.const.copy()
        free = m.idx >= 0
        lo[free] = self.lower[m.idx[free]]
        hi[free] = self.upper[m.idx[free]]
        if not np.all(np.isfinite(lo[:3])) or not np.all(np.isfinite(hi[:3])):
            return None, None
        return lo, hi

    def _rel_radius(self, name: str) -> float:
        lo, hi = self._rel_box(name)
        if lo is None:
            return np.inf
        return float(np.linalg.norm(np.maximum(np.abs(lo[:3]), np.abs(hi[:3]))))

"""The solver's rows of a reduced problem: :class:`ReducedProblem` evaluates the kept constraints'
residuals and their Jacobians with respect to the free vector.

``Kin``, gripper ``PoseDiff`` and robot-robot rows are evaluated one by one through their
constraint type (:mod:`fnlp_bench.nlp.constraints`); the sphere-box and box-box ``Collision`` rows
in one vectorised pass each through the collision kernel
(:func:`~fnlp_bench.nlp.constraints.collision.sphere_box_rows`,
:func:`~fnlp_bench.nlp.constraints.collision.box_box_rows`).  Results are cached per ``x``
(SLSQP asks for the residuals and the Jacobians of the same point separately).
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from fnlp_bench.core import geometry as geo
from fnlp_bench.core import robot as rb
from fnlp_bench.nlp import Constraint, FactoredNLP
from fnlp_bench.nlp.constraints import box_box_rows, eval_kin, posediff_upright_rows, sphere_box_rows
from fnlp_bench.solve.reduce import Reduction


class ReducedProblem(Reduction):
    """The solver-side problem of ``G[subset]``: the :class:`~fnlp_bench.solve.reduce.Reduction`
    and its rows ``h_eq(x) = 0``, ``h_in(x) <= 0`` (see :mod:`fnlp_bench.solve.slsqp`)."""

    def __init__(self, nlp: FactoredNLP, subset: Iterable[str], exclude_types: Iterable[str] = ()):
        super().__init__(nlp, subset, exclude_types)
        self._build_groups()

    def _build_groups(self) -> None:
        """Split rows into vectorised collision groups and the rest (evaluated one by one)."""
        self._loop_rows: list[Constraint] = []
        sb, bb = [], []
        for c in self.rows:
            if c.type == "Collision" and c.subtype in ("robot-object", "robot-table"):
                sb.append(c)
            elif c.type == "Collision" and c.subtype in ("object-object", "object-table"):
                bb.append(c)
            else:
                self._loop_rows.append(c)
        self._sb = sb
        self._bb = bb
        self._sb_q = sorted({c.variables[0] for c in sb})
        self._sb_Dq: np.ndarray | None = None
        self._sb_qi = np.array([self._sb_q.index(c.variables[0]) for c in sb], dtype=int)
        self._sb_box_const = np.array([np.zeros(4) if c.subtype == "robot-object" else np.asarray(c.params["box"])
                                       for c in sb]).reshape(len(sb), 4)
        self._sb_half = np.array([np.asarray(c.params["half"]) for c in sb]).reshape(len(sb), 3)
        self._sb_mask = (np.array([c.params["mask"] for c in sb]) if sb
                         else np.zeros((0, rb.PANDA_SPHERES.num_spheres), dtype=bool))
        self._bb_v1 = [c.variables[0] for c in bb]
        # rows whose second box is a variable: (row, variable), and the row indices as an array
        self._sb_box_rows = [(r, c.variables[1]) for r, c in enumerate(sb) if c.subtype == "robot-object"]
        self._sb_box_rows_a = np.array([r for r, _ in self._sb_box_rows], dtype=int)
        self._bb_rows2 = [(r, c.variables[1]) for r, c in enumerate(bb) if c.subtype == "object-object"]
        self._bb_rows2_a = np.array([r for r, _ in self._bb_rows2], dtype=int)
        self._bb_const2 = np.array([np.zeros(4) if c.subtype == "object-object" else np.asarray(c.params["box"])
                                    for c in bb]).reshape(len(bb), 4)
        self._bb_h1 = np.array([np.asarray(c.params["half1"]) for c in bb]).reshape(len(bb), 3)
        self._bb_h2 = np.array([np.asarray(c.params["half2"]) for c in bb]).reshape(len(bb), 3)

    def _composed(self, c: Constraint) -> tuple:
        """For a ``Kin`` row: the gripper-frame poses :meth:`values` already computed (the same
        call on the same inputs), as ``(old, new)`` :func:`~fnlp_bench.nlp.constraints.kin.eval_kin` takes."""
        out = []
        for frame, rel in ((c.params["old"], c.variables[0]), (c.params["new"], c.variables[1])):
            hit = self._gripper_poses.get((c.variables[frame.arg], rel)) if frame.kind == "gripper" else None
            out.append(None if hit is None else (hit[0], {frame.arg: hit[1]}, hit[2]))
        return tuple(out)

    def _args(self, c: Constraint, vals, kins):
        return [kins[u] if u.startswith("q[") else vals[u] for u in c.variables]

    def evaluate(self, x: np.ndarray):
        """(h_eq, J_eq, h_in, J_in) at ``x`` (``h_in <= 0`` feasible), cached per ``x``."""
        key = x.tobytes()
        if key == self._cache_key:
            return self._cache_val
        out = self._evaluate(x, True)
        self._cache_key, self._cache_val = key, out
        return out

    def residuals(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(h_eq, h_in) at ``x``: :meth:`evaluate`'s residuals (the same numbers), without Jacobians."""
        key = x.tobytes()
        if key == self._cache_key:
            return self._cache_val[0], self._cache_val[2]
        if key == self._hcache_key:
            return self._hcache_val
        heq, _, hin, _ = self._evaluate(x, False)
        self._hcache_key, self._hcache_val = key, (heq, hin)
        return heq, hin

    def _evaluate(self, x: np.ndarray, with_jac: bool):
        vals, jacs, kins = self.values(x, with_jac=with_jac)
        heq = np.empty(self.n_eq)
        hin = np.empty(self.n_in)
        Jeq = np.zeros((self.n_eq, self.n_free)) if with_jac else None
        Jin = np.zeros((self.n_in, self.n_free)) if with_jac else None
        ie = ii = 0
        J = None
        for c in self._loop_rows:
            if c.type == "PoseDiff":  # gripper: only the upright rows remain (they depend on q only)
                q = c.variables[c.params["frame"].arg]
                if with_jac:
                    h, Jq = posediff_upright_rows(c, kins[q])
                    J = np.zeros((3, self.n_free))
                    J += Jq @ jacs[q]
                else:
                    h = np.concatenate(geo.upright_values(kins[q].R, c.params["frame"].mode))
                ne = 2
            elif not with_jac:
                h = c.residual(self._args(c, vals, kins))
                ne = c.n_eq
            else:
                args = self._args(c, vals, kins)
                if c.type == "Kin":
                    h, blocks = eval_kin(c, args, self._composed(c))
                else:
                    h, blocks = c.evaluate(args)
                ne = c.n_eq
                J = np.zeros((len(h), self.n_free))
                for u, b in zip(c.variables, blocks):
                    if b is None:
                        continue
                    J += b @ jacs[u]
            if ne:
                heq[ie:ie + ne] = h[:ne]
                if with_jac:
                    Jeq[ie:ie + ne] = J[:ne]
                ie += ne
            ni = len(h) - ne
            if ni:
                hin[ii:ii + ni] = h[ne:]
                if with_jac:
                    Jin[ii:ii + ni] = J[ne:]
                ii += ni
        if self._sb:
            N = len(self._sb)
            ks = [kins[q] for q in self._sb_q]
            centers = np.array([k.centers for k in ks])[self._sb_qi]
            box = self._sb_box_const.copy()
            if self._sb_box_rows:
                box[self._sb_box_rows_a] = np.array([vals[v] for _, v in self._sb_box_rows])
            h, si, gc, gb = sphere_box_rows(centers, self._sb_mask, box, self._sb_half)
            hin[ii:ii + N] = h
            if with_jac:
                Jc = np.array([k.Jc for k in ks])[self._sb_qi, si]  # (N,3,7)
                vq = np.einsum("nk,nkj->nj", gc, Jc)
                Dq = self._sb_Dq  # (N,7,n): d q / d x is constant
                if Dq is None:
                    Dq = self._sb_Dq = np.array([jacs[q] for q in self._sb_q])[self._sb_qi]
                J = -np.einsum("nj,njm->nm", vq, Dq)
                for r, v in self._sb_box_rows:
                    J[r] -= gb[r] @ jacs[v]
                Jin[ii:ii + N] = J
            ii += N
        if self._bb:
            N = len(self._bb)
            p1 = np.array([vals[v] for v in self._bb_v1])
            p2 = self._bb_const2.copy()
            if self._bb_rows2:
                p2[self._bb_rows2_a] = np.array([vals[v] for _, v in self._bb_rows2])
            h, g1, g2 = box_box_rows(p1, self._bb_h1, p2, self._bb_h2)
            hin[ii:ii + N] = h
            if with_jac:
                D1 = np.array([jacs[v] for v in self._bb_v1])
                J = -np.einsum("nk,nkm->nm", g1, D1)
                for r, v in self._bb_rows2:
                    J[r] -= g2[r] @ jacs[v]
                Jin[ii:ii + N] = J
            ii += N
        return heq, Jeq, hin, Jin

    def violation(self, x: np.ndarray) -> float:
        heq, hin = self.residuals(x)
        v = 0.0
        if len(heq):
            v = max(v, float(np.max(np.abs(heq))))
        if len(hin):
            v = max(v, float(np.max(hin)))
        if self.n_free:
            v = max(v, float(np.max(self.lower - x)), float(np.max(x - self.upper)))
        return v

"""Hand-made planning problems with known answers (tests, docs and the CLI's examples).

* ``handover``: two tables 0.6 m apart, one robot on each (bases 1.0 m apart); b0 (a 0.20 m
  block) starts on r0's table, pad1 lies on r1's table.  Each robot reaches nothing on the other's
  table (the solver's reach certificate: 0.04 m short at the nearest edge), so no relay through a
  table or pad exists and ``on b0 pad1`` needs the handover in the air: ``pick r0 b0, handover r0
  r1 b0, place r1 b0 pad1`` (3 actions; both 2-action plans are out of reach).  The block is
  0.20 m long because a top/top handover of the 0.15 m block is infeasible (two hands above it;
  tests/solve/test_solve.py) and the planner's actions use top grasps by default.
* ``obstacle``: two obstacles fill pad0, where b0 must go: one must be moved first (4 actions;
  b0 fits nowhere between them, beside one of them once the other is gone).  Moving o0 to the
  table comes first in search order and is feasible, but the solver misses it from the nominal
  start (1-10 restarts), so methods differ: some store a false conflict for it and plan with o0
  moved within pad0 (same length; tests/plan/test_planner.py).
* ``unreachable``: one robot, b0 beyond its reach: no plan at any length (every candidate picks
  b0 from its start pose, one stored conflict prunes them all).
"""

from __future__ import annotations

import math

from fnlp_bench.core.scene import Object, Robot, Scene, Table

__all__ = ["CRAFTED", "crafted_problem"]

_TABLE = Table("table", 0.0, 0.0, 0.0, (2.3, 1.24, 0.1), 0.6)
_R0 = Robot("r0", -0.4, -0.3, 0.6, math.pi / 2)
_R1 = Robot("r1", 0.4, -0.3, 0.6, math.pi / 2)
_BLOCK = (0.06, 0.15, 0.09)


def _pad(name: str, x: float, y: float) -> Table:
    return Table(name, x, y, 0.0, (0.2, 0.2, 0.04), 0.64)


def _handover() -> Scene:
    left = Table("table", -0.8, 0.0, 0.0, (0.8, 1.24, 0.1), 0.6)
    right = Table("table1", 0.8, 0.0, 0.0, (0.8, 1.24, 0.1), 0.6)
    robots = (Robot("r0", -0.5, -0.3, 0.6, math.pi / 2), Robot("r1", 0.5, -0.3, 0.6, math.pi / 2))
    return Scene(tables=(left, right, _pad("pad0", -0.95, 0.3), _pad("pad1", 0.95, 0.3)), robots=robots,
                 objects=(Object("b0", "block", (0.06, 0.20, 0.09), "table", (-0.15, 0.0, 0.0)),))


def _obstacle() -> Scene:
    return Scene(tables=(_TABLE, _pad("pad0", -0.3, 0.25)), robots=(_R0,),
                 objects=(Object("b0", "block", _BLOCK, "table", (-0.65, 0.1, 0.0)),
                          Object("o0", "obstacle", (0.06, 0.19, 0.15), "pad0", (-0.055, 0.0, 0.0)),
                          Object("o1", "obstacle", (0.06, 0.19, 0.15), "pad0", (0.055, 0.0, 0.0))))


def _unreachable() -> Scene:
    return Scene(tables=(_TABLE, _pad("pad0", -0.5, 0.3)), robots=(_R0,),
                 objects=(Object("b0", "block", _BLOCK, "table", (1.0, 0.5, 0.0)),))


#: name -> (scene factory, goal, length of the first feasible plan or None)
CRAFTED: dict[str, tuple] = {
    "handover": (_handover, "on b0 pad1", 3),
    "obstacle": (_obstacle, "on b0 pad0", 4),
    "unreachable": (_unreachable, "on b0 pad0", None),
}


def crafted_problem(name: str) -> tuple[Scene, str, int | None]:
    make, goal, length = CRAFTED[name]
    scene = make()
    scene.validate()
    return scene, goal, length

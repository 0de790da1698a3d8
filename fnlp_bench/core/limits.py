"""The workspace: bounds on every input a command accepts (coordinates, sizes, entity counts,
sequence length, render size, solver problem size) and the one-line checks of those that are not
scene fields.

Why bounds (``docs/scene.md``, "Workspace"): outside them a command either stops being right or
stops returning.  Coordinates of 1e4 m and more lose the precision the solver's 1e-5 tolerance
needs (its witness then fails the PyBullet check), PyBullet's TinyRenderer does not return for
scenes 1e8 m away, and the solver's dense SLSQP subproblem grows as (rows x free scalars), about
18 free scalars and 18 rows per action, with an iteration cost cubic in the length: a chain of
handover moves whose initial values are not feasible took 15 s at 30 actions, 143 s at 60, and
23.6 GB at 999.  Every bound is several times what the benchmark's presets use (at most 3 robots,
7 objects, 3 tables, 10 actions, 640 x 480 renders).
"""

from __future__ import annotations

from fnlp_bench.errors import UserError

#: m; |x|, |y| of every table and robot (world frame) and |z| of every table top and robot base.
#: Objects rest on their tables' tops (checked by the scene validator), so they lie in it too.
WORKSPACE_HALF_EXTENT = 10.0
#: rad; |yaw| of tables, robots and object starts (larger angles lose precision in sin / cos).
MAX_ABS_YAW = 100.0
#: m; every full extent of a table or object is at least this.
MIN_EXTENT = 0.001
#: m; most full extent of an object (a box the Panda could move or collide with).
MAX_OBJECT_EXTENT = 2.0
#: m; most full extent of a table.
MAX_TABLE_EXTENT = 20.0
#: Most tables (main table and pads), robots and objects (blocks and obstacles) in a scene.
MAX_TABLES = 64
MAX_ROBOTS = 8
MAX_OBJECTS = 64
#: Most actions in a sequence (file, text or random): the solver's cost grows cubically with it.
MAX_ACTIONS = 50
#: Most pixels along either side of a render.
MAX_RENDER_SIDE = 4096
#: Most (free scalars x rows) of the solver's reduced problem, the size of its dense Jacobian
#: (16e6 cells = 128 MB); 50-action instances of the +Blocks / +Robots sizes have up to 4.3e6.
MAX_SOLVER_CELLS = 16_000_000


def check_sequence_length(n: int, where: str = "action sequence") -> None:
    """A one-line :class:`UserError` when a sequence of ``n`` actions exceeds :data:`MAX_ACTIONS`."""
    if n > MAX_ACTIONS:
        raise UserError(f"{where}: {n} actions, more than the workspace's limit of {MAX_ACTIONS} "
                        f"(core.limits.MAX_ACTIONS, docs/scene.md 'Workspace'); split it into sequences of at most {MAX_ACTIONS}")


def check_render_size(width: int, height: int) -> None:
    """A one-line :class:`UserError` when a render side is not in ``[1, MAX_RENDER_SIDE]``."""
    for label, v in (("width", width), ("height", height)):
        if not 1 <= int(v) <= MAX_RENDER_SIDE:
            raise UserError(f"render {label} {v}: expected 1..{MAX_RENDER_SIDE} pixels "
                            f"(core.limits.MAX_RENDER_SIDE, docs/scene.md 'Workspace'); use a smaller image")


def check_solver_size(n_free: int, n_rows: int) -> None:
    """A one-line :class:`UserError` when the solver's dense problem exceeds :data:`MAX_SOLVER_CELLS`."""
    if n_free * n_rows > MAX_SOLVER_CELLS:
        raise UserError(f"the solver's problem has {n_free} free scalars x {n_rows} rows, more than the workspace's "
                        f"limit of {MAX_SOLVER_CELLS} (core.limits.MAX_SOLVER_CELLS, docs/scene.md 'Workspace'); "
                        "use fewer robots, objects or actions")

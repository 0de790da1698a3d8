"""Scene description: tables, Panda robots and box objects, plus a random scene generator.

Conventions (all lengths in metres, all angles in radians, world frame z up):

* :class:`Table` is a box whose *top-face centre* has world pose ``(x, y, top_z, yaw)``.
  The table frame is that top-centre frame (z up, x along ``size[0]``); the box occupies
  ``z in [top_z - size[2], top_z]``.
* :class:`Robot` is the base frame of a Franka Panda in the world, mounted on a table top
  (``z`` equals that table's ``top_z``).
* :class:`Object` is a box of full extents ``size = (sx, sy, sz)`` in its own frame.  It
  starts resting on its ``parent`` table: ``start = (x, y, yaw)`` is the pose of its centre
  in the parent's top frame, and the centre height ``sz / 2`` above the top is implied.

Scenes are plain frozen data; they serialise to JSON exactly (floats via ``repr``).  Random scenes
are drawn by :mod:`fnlp_bench.core.sampling` (whose ranges are the constants below).  The module is
about 630 lines because the data classes, their JSON form and :meth:`Scene.validate` (its one-line
messages and its O(n log n) overlap sweep) belong together.  The bounds it checks are in
:mod:`fnlp_bench.core.limits`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from fnlp_bench.core import limits as lim
from fnlp_bench.core.geometry import point_in_rect, rect_circle_distance, rect_corners, rects_overlap, wrap_angle
from fnlp_bench.errors import UserError, suggest

__all__ = [
    "Table",
    "Robot",
    "Object",
    "Scene",
    "OBJECT_KINDS",
    "rect_corners",
    "rects_overlap",
]

#: Allowed values of :attr:`Object.kind`.
OBJECT_KINDS: tuple[str, ...] = ("block", "obstacle")

# ----------------------------------------------------------------------------------------
# Random scene generator constants (metres / radians).  See :func:`random_scene`.
# ----------------------------------------------------------------------------------------
#: Main table name, nominal full extents (x, y, z) and relative jitter of its x/y size.
MAIN_TABLE_NAME = "table"
MAIN_TABLE_SIZE: tuple[float, float, float] = (2.3, 1.24, 0.1)
MAIN_TABLE_SIZE_JITTER = 0.05  # each of sx, sy scaled by U(1 - j, 1 + j)
MAIN_TABLE_TOP_Z = 0.6

#: Goal pads: small fixed tables standing on the main table (top at 0.6 + 0.04 = 0.64).
PAD_SIZE: tuple[float, float, float] = (0.2, 0.2, 0.04)
PAD_YAW_RANGE: tuple[float, float] = (-math.pi, math.pi)

#: Robot base slots on the main table top: (x, y, yaw) nominal; r0, r1 face +y, r2 faces -y.
ROBOT_SLOTS: tuple[tuple[float, float, float], ...] = (
    (-0.4, -0.3, math.pi / 2),
    (0.4, -0.3, math.pi / 2),
    (0.0, 0.45, -math.pi / 2),
)
ROBOT_XY_JITTER = 0.05  # each of x, y + U(-j, j)
ROBOT_YAW_JITTER = 0.1  # yaw + U(-j, j)
MAX_ROBOTS = len(ROBOT_SLOTS)

#: ``robot_layout="random"`` (paper §V-A: "the position of the objects, robots and tables is
#: randomized"): each robot stands on one of the two long sides of the main table, chosen
#: uniformly, the near side (y = -0.3, facing +y) or the far side (y = 0.45, facing -y), at x
#: uniform in :data:`ROBOT_RANDOM_X`, with the same y / yaw jitter as the slots; bases at least
#: :data:`ROBOT_MIN_SEPARATION` apart (rejection sampling, :data:`MAX_SAMPLING_TRIES`).
ROBOT_LAYOUTS: tuple[str, ...] = ("slots", "random")
ROBOT_SIDES: tuple[tuple[float, float], ...] = ((-0.3, math.pi / 2), (0.45, -math.pi / 2))
ROBOT_RANDOM_X: tuple[float, float] = (-0.6, 0.6)
ROBOT_MIN_SEPARATION = 0.6
#: Robots on opposite sides face each other 0.75 m apart: at home (0.51 m reach forward) their arms
#: would touch for |dx| < 0.15 m, a trivial keyframe-0 conflict, so such pairs keep |dx| >= this.
ROBOT_FACING_MIN_DX = 0.3

#: Blocks: nominal full extents, relative jitter per dimension, cap on sx (grasp across x).
BLOCK_SIZE: tuple[float, float, float] = (0.06, 0.15, 0.09)
BLOCK_SIZE_JITTER = 0.10  # each dimension scaled by U(1 - j, 1 + j)
BLOCK_MAX_SX = 0.066  # finger span is 2 * 0.04 = 0.08 m

#: Obstacles: fixed sx, uniform sy and sz ranges.
OBSTACLE_SX = 0.06
OBSTACLE_SY_RANGE: tuple[float, float] = (0.25, 0.35)
OBSTACLE_SZ_RANGE: tuple[float, float] = (0.15, 0.22)

#: Workspace rectangle (main-table top frame) in which pad and object centres are sampled.
WORKSPACE_X: tuple[float, float] = (-0.85, 0.85)
WORKSPACE_Y: tuple[float, float] = (-0.15, 0.45)
OBJECT_YAW_RANGE: tuple[float, float] = (-math.pi, math.pi)

#: Minimum gap between sampled footprints (objects, pads), and robot base keep-out radius.
FOOTPRINT_CLEARANCE = 0.02
ROBOT_BASE_KEEPOUT = 0.15
#: Rejection-sampling attempts per pad / object before giving up.
MAX_SAMPLING_TRIES = 2000

#: Radius of the Panda base footprint used by :meth:`Scene.validate` (objects may not overlap it).
ROBOT_BASE_RADIUS = 0.1
#: Tolerance for "robot base is on a table top" and containment tests.
_TOL = 1e-6


# ----------------------------------------------------------------------------------------
# Data classes
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Table:
    """A static box table.

    ``(x, y, top_z, yaw)`` is the world pose of the centre of its top face (the table
    frame, z up); ``size = (sx, sy, sz)`` are full extents in metres.
    """

    name: str
    x: float
    y: float
    yaw: float
    size: tuple[float, float, float]
    top_z: float

    def footprint(self) -> tuple[float, float, float, float, float]:
        """World footprint rectangle ``(x, y, yaw, sx, sy)``."""
        return (self.x, self.y, self.yaw, self.size[0], self.size[1])

    def z_range(self) -> tuple[float, float]:
        """World z interval ``(bottom, top)`` occupied by the box."""
        return (self.top_z - self.size[2], self.top_z)


@dataclass(frozen=True)
class Robot:
    """A Franka Panda whose base frame has world pose ``(x, y, z, yaw)`` (on a table top)."""

    name: str
    x: float
    y: float
    z: float
    yaw: float


@dataclass(frozen=True)
class Object:
    """A box object (``kind`` is ``'block'`` or ``'obstacle'``).

    ``size`` are full extents (sx, sy, sz) in metres in the object frame. ``start =
    (x, y, yaw)`` is its centre pose in the top frame of table ``parent``; the centre lies
    ``sz / 2`` above the table top.
    """

    name: str
    kind: str
    size: tuple[float, float, float]
    parent: str
    start: tuple[float, float, float]


def _fmt(v: Any) -> str:
    if isinstance(v, tuple):
        v = list(v)
    try:
        return json.dumps(v)
    except (TypeError, ValueError):
        return repr(v)


@dataclass(frozen=True)
class Scene:
    """A complete scene: tables, robots and objects (names unique across all three)."""

    tables: tuple[Table, ...]
    robots: tuple[Robot, ...]
    objects: tuple[Object, ...]

    # ------------------------------------------------------------------ lookup
    # The name tuples are cached on first use (a scene is immutable; the search asks for them
    # millions of times).
    @cached_property
    def names(self) -> tuple[str, ...]:
        """All entity names in order tables, robots, objects."""
        return (
            tuple(t.name for t in self.tables)
            + tuple(r.name for r in self.robots)
            + tuple(o.name for o in self.objects)
        )

    @cached_property
    def table_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tables)

    @cached_property
    def robot_names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.robots)

    @cached_property
    def object_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.objects)

    def _find(self, name: str, items: Sequence[Any], what: str) -> Any:
        for it in items:
            if it.name == name:
                return it
        if what != "entity":
            for other, label in ((self.tables, "a table"), (self.robots, "a robot"), (self.objects, "an object")):
                if any(it.name == name for it in other):
                    raise UserError(
                        f"{name!r} is {label}, not a {what}; use one of the {what} names: "
                        + ", ".join(it.name for it in items)
                    )
        raise UserError(f"unknown {what} {name!r}{suggest(str(name), [it.name for it in items])}")

    def entity(self, name: str) -> Table | Robot | Object:
        """The table, robot or object called ``name`` (UserError with a suggestion if unknown)."""
        return self._find(name, (*self.tables, *self.robots, *self.objects), "entity")

    def table(self, name: str) -> Table:
        """The table called ``name``."""
        return self._find(name, self.tables, "table")

    def robot(self, name: str) -> Robot:
        """The robot called ``name``."""
        return self._find(name, self.robots, "robot")

    def object(self, name: str) -> Object:
        """The object called ``name``."""
        return self._find(name, self.objects, "object")

    def is_table(self, name: str) -> bool:
        """True when ``name`` is one of the scene's tables."""
        return any(t.name == name for t in self.tables)

    def is_robot(self, name: str) -> bool:
        """True when ``name`` is one of the scene's robots."""
        return any(r.name == name for r in self.robots)

    def kind_of(self, name: str) -> str:
        """``'table'``, ``'robot'`` or ``'object'`` for an entity name."""
        e = self.entity(name)
        return "table" if isinstance(e, Table) else "robot" if isinstance(e, Robot) else "object"

    # ------------------------------------------------------------------ geometry
    def table_frame(self, name: str) -> np.ndarray:
        """4x4 homogeneous transform world <- top-centre frame of table ``name``."""
        t = self.table(name)
        c, s = math.cos(t.yaw), math.sin(t.yaw)
        return np.array(
            [[c, -s, 0.0, t.x], [s, c, 0.0, t.y], [0.0, 0.0, 1.0, t.top_z], [0.0, 0.0, 0.0, 1.0]]
        )

    def object_start_world(self, name: str) -> tuple[float, float, float, float]:
        """World pose ``(x, y, z, yaw)`` of the centre of object ``name`` at the start.

        The yaw is wrapped to ``[-pi, pi)``.
        """
        o = self.object(name)
        return _start_world(o, self.table(o.parent))

    def object_start_footprint(self, name: str) -> tuple[float, float, float, float, float]:
        """World footprint rectangle ``(x, y, yaw, sx, sy)`` of object ``name`` at the start."""
        o = self.object(name)
        x, y, _, yaw = self.object_start_world(name)
        return (x, y, yaw, o.size[0], o.size[1])

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-compatible dict (lists instead of tuples)."""
        return {
            "tables": [
                {"name": t.name, "x": t.x, "y": t.y, "yaw": t.yaw, "size": list(t.size), "top_z": t.top_z}
                for t in self.tables
            ],
            "robots": [{"name": r.name, "x": r.x, "y": r.y, "z": r.z, "yaw": r.yaw} for r in self.robots],
            "objects": [
                {"name": o.name, "kind": o.kind, "size": list(o.size), "parent": o.parent, "start": list(o.start)}
                for o in self.objects
            ],
        }

    def to_json(self, indent: int | None = 2) -> str:
        """JSON text; floats are written with ``repr`` so :meth:`from_json` round-trips exactly."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, d: Any, validate: bool = True) -> Scene:
        """Build a scene from a dict (as produced by :meth:`to_dict`).

        Raises a one-line :class:`UserError` naming the bad field (e.g.
        ``scene.objects[2].size: expected 3 positive numbers (got [0.1, -1])``).  With
        ``validate`` (default) the result is also checked by :meth:`validate`.
        """
        _check_keys(d, "scene", ("tables", "robots", "objects"))
        tables = tuple(_parse_table(v, f"scene.tables[{i}]") for i, v in enumerate(_list(d["tables"], "scene.tables")))
        robots = tuple(_parse_robot(v, f"scene.robots[{i}]") for i, v in enumerate(_list(d["robots"], "scene.robots")))
        objects = tuple(
            _parse_object(v, f"scene.objects[{i}]") for i, v in enumerate(_list(d["objects"], "scene.objects"))
        )
        scene = cls(tables=tables, robots=robots, objects=objects)
        if validate:
            scene.validate()
        return scene

    @classmethod
    def from_json(cls, text: str, validate: bool = True) -> Scene:
        """Parse JSON text (see :meth:`from_dict`)."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise UserError(f"scene: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
        return cls.from_dict(d, validate=validate)

    def save(self, path: str | Path) -> None:
        """Write :meth:`to_json` to ``path``."""
        Path(path).write_text(self.to_json() + "\n")

    @classmethod
    def load(cls, path: str | Path, validate: bool = True) -> Scene:
        """Read a scene JSON file; errors are prefixed with the path."""
        p = Path(path)
        try:
            text = p.read_text()
        except FileNotFoundError:
            raise UserError(f"scene file {str(p)!r} not found; check the path") from None
        except OSError as e:
            raise UserError(f"cannot read scene file {str(p)!r}: {e.strerror}") from None
        try:
            return cls.from_json(text, validate=validate)
        except UserError as e:
            raise UserError(f"{p}: {e}") from None

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Check the scene; raise a one-line :class:`UserError` naming the first problem.

        Checks: unique names across tables, robots and objects; finite numbers; positive
        sizes; object kinds; known parent tables; object start centres on their table top
        (margin 0); no overlapping object start footprints (oriented rectangles, for boxes
        whose height ranges overlap), no object overlapping another table (e.g. a pad) or a
        robot base (radius :data:`ROBOT_BASE_RADIUS`); no two tables intersecting; each
        robot base on some table top; and the workspace of :mod:`fnlp_bench.core.limits`
        (counts first, then coordinates, yaws and extents).  The overlap checks take
        O(n log n) (:meth:`_check_start_overlaps`).  A scene is immutable, so a scene that passed
        once is not checked again (``build_nlp`` validates on every call).
        """
        if self.__dict__.get("_valid"):
            return
        self._validate()
        object.__setattr__(self, "_valid", True)

    def _validate(self) -> None:
        groups = (("tables", self.tables), ("robots", self.robots), ("objects", self.objects))
        for (group, items), most in zip(groups, (lim.MAX_TABLES, lim.MAX_ROBOTS, lim.MAX_OBJECTS)):
            if len(items) > most:
                raise UserError(
                    f"scene.{group}: {len(items)} entries, more than the workspace's limit of {most} "
                    f"(core.limits.MAX_{group.upper()}, docs/scene.md 'Workspace'); use at most {most}"
                )
        seen: dict[str, str] = {}
        for group, items in groups:
            for i, it in enumerate(items):
                where = f"scene.{group}[{i}]"
                if not isinstance(it.name, str) or not it.name or any(ch.isspace() for ch in it.name):
                    raise UserError(f"{where}.name: expected a non-empty name without spaces (got {_fmt(it.name)})")
                if it.name in seen:
                    raise UserError(
                        f"{where}.name: duplicate name {it.name!r} (already used by {seen[it.name]}); "
                        "names must be unique across tables, robots and objects"
                    )
                seen[it.name] = where
                for field in ("x", "y", "z", "yaw", "top_z"):
                    if hasattr(it, field):
                        v = getattr(it, field)
                        if not _is_num(v) or not math.isfinite(v):
                            raise UserError(f"{where}.{field} ({it.name!r}): expected a finite number (got {_fmt(v)})")
                        _check_bound(where, field, it.name, v)
                if hasattr(it, "size"):
                    s = it.size
                    if (
                        not isinstance(s, (tuple, list))
                        or len(s) != 3
                        or not all(_is_num(v) and math.isfinite(v) and v > 0 for v in s)
                    ):
                        raise UserError(
                            f"{where}.size ({it.name!r}): expected 3 positive numbers (got {_fmt(s)})"
                        )
                    most = lim.MAX_OBJECT_EXTENT if group == "objects" else lim.MAX_TABLE_EXTENT
                    if not all(lim.MIN_EXTENT <= v <= most for v in s):
                        raise UserError(
                            f"{where}.size ({it.name!r}): {_fmt(s)} has an extent outside the workspace's "
                            f"[{lim.MIN_EXTENT:g}, {most:g}] m (docs/scene.md 'Workspace'); use sizes in that range"
                        )
                if hasattr(it, "start"):
                    s = it.start
                    if not isinstance(s, (tuple, list)) or len(s) != 3 or not all(
                        _is_num(v) and math.isfinite(v) for v in s
                    ):
                        raise UserError(
                            f"{where}.start ({it.name!r}): expected 3 finite numbers [x, y, yaw] (got {_fmt(s)})"
                        )
                    _check_bound(where, "start[2]", it.name, s[2])
                if hasattr(it, "kind") and it.kind not in OBJECT_KINDS:
                    raise UserError(
                        f"{where}.kind ({it.name!r}): expected one of {', '.join(OBJECT_KINDS)} (got {_fmt(it.kind)})"
                    )

        tnames = self.table_names
        for i, o in enumerate(self.objects):
            where = f"scene.objects[{i}]"
            if o.parent not in tnames:
                raise UserError(
                    f"{where}.parent ({o.name!r}): unknown table {o.parent!r}{suggest(str(o.parent), tnames)}"
                )
            t = self.table(o.parent)
            if abs(o.start[0]) > t.size[0] / 2 + _TOL or abs(o.start[1]) > t.size[1] / 2 + _TOL:
                raise UserError(
                    f"{where}.start ({o.name!r}): centre ({o.start[0]:g}, {o.start[1]:g}) is outside the top of "
                    f"table {t.name!r} (|x| <= {t.size[0] / 2:g}, |y| <= {t.size[1] / 2:g}); move it onto the table"
                )

        self._check_start_overlaps()
        for i, a in enumerate(self.tables):
            for j in range(i + 1, len(self.tables)):
                b = self.tables[j]
                if _intervals_overlap(a.z_range(), b.z_range()) and rects_overlap(a.footprint(), b.footprint()):
                    raise UserError(
                        f"scene.tables[{j}] ({b.name!r}) intersects table {a.name!r}; move one of them"
                    )
        for i, r in enumerate(self.robots):
            if not any(
                abs(r.z - t.top_z) <= _TOL and point_in_rect(t.footprint(), r.x, r.y) for t in self.tables
            ):
                raise UserError(
                    f"scene.robots[{i}] ({r.name!r}): base ({r.x:g}, {r.y:g}, {r.z:g}) is not on any table top; "
                    "set z to a table's top_z and (x, y) inside that table"
                )

    def _check_start_overlaps(self) -> None:
        """The start-overlap checks of :meth:`validate` (object vs object, table, robot base), in
        O(n log n) for n objects plus the pairs whose bounding boxes meet (:func:`_box_pairs`).

        The first problem reported is the one the plain pairwise scan would report: objects in
        order, each against the later objects, then the other tables, then the robot bases.
        """
        n = len(self.objects)
        if not n:
            return
        tables = {t.name: t for t in self.tables}  # (lookups by name would make this O(n^2))
        fps, zr = [], []
        for o in self.objects:
            t = tables[o.parent]
            x, y, _, yaw = _start_world(o, t)
            fps.append((x, y, yaw, o.size[0], o.size[1]))  # as object_start_footprint
            zr.append((t.top_z, t.top_z + o.size[2]))
        lo, hi = _aabbs(fps)
        z = np.array(zr, dtype=float)
        first: dict[int, int] = {}  # object i -> the first later object j it overlaps
        for i, j in _box_pairs(lo, hi):
            if _intervals_overlap(zr[i], zr[j]) and rects_overlap(fps[i], fps[j]):
                first[i] = min(j, first.get(i, j))
        tfps = [t.footprint() for t in self.tables]
        tlo, thi = _aabbs(tfps)
        tz = np.array([t.z_range() for t in self.tables], dtype=float).reshape(-1, 2)
        rxy = np.array([(r.x, r.y) for r in self.robots], dtype=float).reshape(-1, 2)
        rz = np.array([(r.z, r.z + 0.1) for r in self.robots], dtype=float).reshape(-1, 2)
        for i, a in enumerate(self.objects):
            if i in first:
                j = first[i]
                raise UserError(
                    f"scene.objects[{j}] ({self.objects[j].name!r}) overlaps {a.name!r} at the start; "
                    "move one of them so their footprints are disjoint"
                )
            near = np.all((tlo < hi[i] + _BOX_SLACK) & (lo[i] < thi + _BOX_SLACK), axis=1) & _bands_meet(z[i], tz)
            for k in np.nonzero(near)[0]:
                t = self.tables[k]
                if t.name != a.parent and _intervals_overlap(zr[i], t.z_range()) and rects_overlap(fps[i], tfps[k]):
                    raise UserError(
                        f"scene.objects[{i}] ({a.name!r}) intersects table {t.name!r} at the start; "
                        f"move it off {t.name!r} or set its parent to {t.name!r}"
                    )
            gap = np.maximum(np.maximum(lo[i] - rxy, rxy - hi[i]), 0.0)
            near = (np.hypot(gap[:, 0], gap[:, 1]) < ROBOT_BASE_RADIUS + _BOX_SLACK) & _bands_meet(z[i], rz)
            for k in np.nonzero(near)[0]:
                r = self.robots[k]
                if _intervals_overlap(zr[i], (r.z, r.z + 0.1)) and (
                    rect_circle_distance(fps[i], r.x, r.y) < ROBOT_BASE_RADIUS
                ):
                    raise UserError(
                        f"scene.objects[{i}] ({a.name!r}) overlaps the base of robot {r.name!r} "
                        f"(keep it > {ROBOT_BASE_RADIUS:g} m from ({r.x:g}, {r.y:g})); move it"
                    )


#: m; bounding boxes are compared with this slack, so that the exact tests decide every pair whose
#: boxes touch or nearly touch (a filter, never a verdict: rounding in the boxes is ~1e-15 m).
_BOX_SLACK = 1e-6


def _aabbs(fps: Sequence[tuple[float, float, float, float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounding boxes ``(lo (n, 2), hi (n, 2))`` of footprints ``(x, y, yaw, sx, sy)``."""
    f = np.array(fps, dtype=float).reshape(-1, 5)
    c, s = np.abs(np.cos(f[:, 2])), np.abs(np.sin(f[:, 2]))
    half = 0.5 * np.stack([c * f[:, 3] + s * f[:, 4], s * f[:, 3] + c * f[:, 4]], axis=1)
    return f[:, :2] - half, f[:, :2] + half


def _bands_meet(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per row of ``b`` (n, 2): whether it and the height interval ``a`` overlap (as :func:`_intervals_overlap`)."""
    return np.minimum(a[1], b[:, 1]) - np.maximum(a[0], b[:, 0]) > 1e-9


def _box_pairs(lo: np.ndarray, hi: np.ndarray) -> list[tuple[int, int]]:
    """Pairs ``(i, j)``, ``i < j``, of boxes that overlap or come within :data:`_BOX_SLACK`, by sort
    and sweep along the axis where the box centres spread most: O(n log n + pairs met on that axis)."""
    n = len(lo)
    if n < 2:
        return []
    ax = int(np.argmax(np.ptp(lo + hi, axis=0)))
    other = 1 - ax
    order = np.argsort(lo[:, ax], kind="stable")
    slo, shi = lo[order], hi[order]
    ends = np.searchsorted(slo[:, ax], shi[:, ax] + _BOX_SLACK, side="left")
    out: list[tuple[int, int]] = []
    for p in range(n):
        q = np.arange(p + 1, max(p + 1, int(ends[p])))
        if not len(q):
            continue
        q = q[(slo[q, other] < shi[p, other] + _BOX_SLACK) & (slo[p, other] < shi[q, other] + _BOX_SLACK)]
        i = int(order[p])
        for j in order[q]:
            out.append((min(i, int(j)), max(i, int(j))))
    return out


def _start_world(o: Object, t: Table) -> tuple[float, float, float, float]:
    """World pose ``(x, y, z, yaw)`` of the centre of object ``o`` at its start on table ``t`` (yaw wrapped)."""
    c, s = math.cos(t.yaw), math.sin(t.yaw)
    x, y, yaw = o.start
    return (t.x + c * x - s * y, t.y + s * x + c * y, t.top_z + o.size[2] / 2.0, wrap_angle(t.yaw + yaw))


def _check_bound(where: str, field: str, name: str, v: float) -> None:
    """A one-line UserError when coordinate ``field`` (x, y, z, top_z, or a yaw) leaves the workspace."""
    most, unit = (lim.MAX_ABS_YAW, "rad") if "yaw" in field or field == "start[2]" else (lim.WORKSPACE_HALF_EXTENT, "m")
    if abs(v) > most:
        raise UserError(
            f"{where}.{field} ({name!r}): {v:g} is outside the workspace (|{field}| <= {most:g} {unit}, "
            "docs/scene.md 'Workspace'); move the scene near the origin"
            + (" or wrap the angle to [-pi, pi]" if unit == "rad" else "")
        )


def _intervals_overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return min(a[1], b[1]) - max(a[0], b[0]) > 1e-9


# ----------------------------------------------------------------------------------------
# Parsing helpers (one-line errors with a field path)
# ----------------------------------------------------------------------------------------
def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _check_keys(d: Any, where: str, keys: Sequence[str]) -> None:
    if not isinstance(d, dict):
        raise UserError(f"{where}: expected an object with keys {', '.join(keys)} (got {_fmt(d)[:60]})")
    for k in keys:
        if k not in d:
            raise UserError(f"{where}: missing key {k!r}")
    for k in d:
        if k not in keys:
            raise UserError(f"{where}: unknown key {k!r}{suggest(str(k), keys)}")


def _list(v: Any, where: str) -> list[Any]:
    if not isinstance(v, list):
        raise UserError(f"{where}: expected a list (got {_fmt(v)[:60]})")
    return v


def _str(v: Any, where: str) -> str:
    if not isinstance(v, str) or not v:
        raise UserError(f"{where}: expected a non-empty string (got {_fmt(v)[:60]})")
    return v


def _num(v: Any, where: str) -> float:
    if not _is_num(v) or not math.isfinite(float(v)):
        raise UserError(f"{where}: expected a finite number (got {_fmt(v)[:60]})")
    return float(v)


def _vec(v: Any, n: int, where: str, positive: bool, what: str = "") -> tuple[float, ...]:
    ok = isinstance(v, list) and len(v) == n and all(_is_num(x) and math.isfinite(float(x)) for x in v)
    if ok and positive:
        ok = all(float(x) > 0 for x in v)
    if not ok:
        kind = "positive numbers" if positive else "finite numbers"
        raise UserError(f"{where}: expected {n} {kind}{what} (got {_fmt(v)[:60]})")
    return tuple(float(x) for x in v)


def _parse_table(d: Any, where: str) -> Table:
    _check_keys(d, where, ("name", "x", "y", "yaw", "size", "top_z"))
    return Table(
        name=_str(d["name"], f"{where}.name"),
        x=_num(d["x"], f"{where}.x"),
        y=_num(d["y"], f"{where}.y"),
        yaw=_num(d["yaw"], f"{where}.yaw"),
        size=_vec(d["size"], 3, f"{where}.size", positive=True),  # type: ignore[arg-type]
        top_z=_num(d["top_z"], f"{where}.top_z"),
    )


def _parse_robot(d: Any, where: str) -> Robot:
    _check_keys(d, where, ("name", "x", "y", "z", "yaw"))
    return Robot(
        name=_str(d["name"], f"{where}.name"),
        x=_num(d["x"], f"{where}.x"),
        y=_num(d["y"], f"{where}.y"),
        z=_num(d["z"], f"{where}.z"),
        yaw=_num(d["yaw"], f"{where}.yaw"),
    )


def _parse_object(d: Any, where: str) -> Object:
    _check_keys(d, where, ("name", "kind", "size", "parent", "start"))
    kind = _str(d["kind"], f"{where}.kind")
    if kind not in OBJECT_KINDS:
        raise UserError(f"{where}.kind: expected one of {', '.join(OBJECT_KINDS)} (got {_fmt(kind)}){suggest(kind, OBJECT_KINDS)}")
    return Object(
        name=_str(d["name"], f"{where}.name"),
        kind=kind,
        size=_vec(d["size"], 3, f"{where}.size", positive=True),  # type: ignore[arg-type]
        parent=_str(d["parent"], f"{where}.parent"),
        start=_vec(d["start"], 3, f"{where}.start", positive=False, what=" [x, y, yaw]"),  # type: ignore[arg-type]
    )

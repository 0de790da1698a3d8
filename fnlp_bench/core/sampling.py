"""Random instances: scenes (:func:`random_scene`), "interesting" action sequences (symbolically
valid by construction, :func:`random_sequence`) and the one seeded instance draw (:func:`instance`)
that generation, the benchmarks and the CLI share.

Scenes: see :func:`random_scene` for the layout; every range is a constant of
:mod:`fnlp_bench.core.scene`.

Sequences: 
a sequence is a list of *moves*; a move carries one object to a new support and leaves every
gripper empty:

* a direct move ``pick r o; place r o s`` (2 actions), or
* a handover move ``pick r o; handover r w o; place w o s`` (3 actions), or
* a final lone ``pick r o`` (1 action; the sequence ends with the object held).

A sequence of length ``L`` is a random composition of ``L`` into parts of 2 and 3, drawn with
probability proportional to ``handover_weight ** (number of 3-parts)`` (1: uniform over the
compositions); an odd length uses, with probability ``LONE_PICK_P``, moves of 2 and a final lone
pick instead.  Uniform compositions make handover moves more frequent in longer sequences (a share
of 0.190 of the moves at lengths 4-7, 0.245 at 8-10); :func:`matched_handover_weight` gives the
weight with which a length range has the same expected share of handover moves as another
(:func:`handover_move_share`).  The
*goal type* decides which objects move where (``rng`` draws it uniformly unless given):

* ``tower``: blocks are stacked, the first on a pad (or the table), each next one on the previous;
* ``rearrange``: blocks move to random pads, the table, or on top of other clear blocks;
* ``obstacle``: an obstacle is moved away first (to the table or a pad), then a tower or a
  rearrangement follows.

Robot and target choice (calibrates the feasible/infeasible mix, see the dataset card): with
probability ``NEAR_ROBOT_P`` the robot whose base is nearest to the object's nominal location
picks it (and, in a handover move, the robot nearest to the target support receives it),
otherwise a uniformly random robot acts; in a direct move, with probability ``NEAR_ROBOT_P`` a
support farther than ``TARGET_REACH`` from the acting robot's base is replaced by a random one
within it (a tower then restarts on it), when one exists.  Nominal locations are tracked symbolically: start position, pad / support
object position after a place, the midpoint of the two robots after a handover.  Reachability
itself is decided by the NLP.  Every generated sequence is validated with :func:`fnlp_bench.core.actions.simulate`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import numpy as np

from fnlp_bench.core.actions import Action, SymbolicState, apply, initial_state, simulate
from fnlp_bench.core.limits import check_sequence_length
from fnlp_bench.core.geometry import GRASP_MODES, point_in_rect, rect_circle_distance, rect_corners, rects_overlap
from fnlp_bench.core.scene import (
    BLOCK_MAX_SX, BLOCK_SIZE, BLOCK_SIZE_JITTER, FOOTPRINT_CLEARANCE, MAIN_TABLE_NAME, MAIN_TABLE_SIZE,
    MAIN_TABLE_SIZE_JITTER, MAIN_TABLE_TOP_Z, MAX_ROBOTS, MAX_SAMPLING_TRIES, Object, OBJECT_YAW_RANGE,
    OBSTACLE_SX, OBSTACLE_SY_RANGE, OBSTACLE_SZ_RANGE, PAD_SIZE, PAD_YAW_RANGE, Robot, ROBOT_BASE_KEEPOUT,
    ROBOT_FACING_MIN_DX, ROBOT_LAYOUTS, ROBOT_MIN_SEPARATION, ROBOT_RANDOM_X, ROBOT_SIDES, ROBOT_SLOTS,
    ROBOT_XY_JITTER, ROBOT_YAW_JITTER, Scene, Table, WORKSPACE_X, WORKSPACE_Y
)
from fnlp_bench.errors import UserError

GOAL_TYPES = ("tower", "rearrange", "obstacle")
NEAR_ROBOT_P = 0.9
TARGET_REACH = 0.75  #: m, horizontal base-to-support distance counted as "within reach" when choosing a place target
LONE_PICK_P = 0.5


def _options(L: int) -> list[int]:
    """The numbers of 3-parts of the compositions of ``L`` into parts of 2 and 3."""
    return [n3 for n3 in range(L // 3 + 1) if (L - 3 * n3) % 2 == 0]


def _compositions(L: int, rng: np.random.Generator, handover_weight: float = 1.0) -> list[int]:
    if L < 2:
        raise UserError(f"sequence length must be >= 2 (got {L}): every move is at least pick + place")
    options = _options(L)
    if not options:
        raise UserError(f"cannot compose a sequence of length {L} from moves of 2 and 3 actions")
    if handover_weight == 1.0:  # uniform (the rng draw of the presets made before the weight existed)
        n3 = options[rng.integers(len(options))]
    else:
        n3 = options[rng.choice(len(options), p=_probabilities(options, handover_weight))]
    parts = [3] * n3 + [2] * ((L - 3 * n3) // 2)
    rng.shuffle(parts)
    return parts


def _probabilities(options: list[int], handover_weight: float) -> np.ndarray:
    """Probability of each composition (by its number of 3-parts) under ``handover_weight``."""
    w = np.array([float(handover_weight) ** k for k in options])
    return w / w.sum()


def handover_move_share(lengths: tuple[int, int], handover_weight: float = 1.0) -> float:
    """Expected share of handover moves among all moves, lengths uniform in ``lengths`` (inclusive).

    Exact under :func:`random_sequence`'s composition rule (a lone final pick counts as a move)
    for scenes with at least two robots.
    """
    if not handover_weight > 0:
        raise UserError(f"handover_weight must be > 0 (got {handover_weight})")
    hand = moves = 0.0
    for L in range(lengths[0], lengths[1] + 1):
        options = _options(L)
        p = _probabilities(options, handover_weight)
        h = float(np.dot(p, options))
        m = float(np.dot(p, [k + (L - 3 * k) // 2 for k in options]))
        if L % 2 == 1:  # lone final pick: L // 2 two-action moves and the pick, no handover
            h = (1 - LONE_PICK_P) * h
            m = LONE_PICK_P * (L // 2 + 1) + (1 - LONE_PICK_P) * m
        hand += h
        moves += m
    return hand / moves


@lru_cache(maxsize=None)
def matched_handover_weight(lengths: tuple[int, int], reference: tuple[int, int]) -> float:
    """The ``handover_weight`` with which ``lengths`` has the share of handover moves that
    ``reference`` has with uniform compositions (bisection on the log weight, 60 steps)."""
    target = handover_move_share(reference)
    lo, hi = -10.0, 10.0
    if not handover_move_share(lengths, np.exp(lo)) <= target <= handover_move_share(lengths, np.exp(hi)):
        raise UserError(f"no handover weight gives lengths {lengths} the handover share of {reference}")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if handover_move_share(lengths, float(np.exp(mid))) < target:
            lo = mid
        else:
            hi = mid
    return round(float(np.exp(0.5 * (lo + hi))), 6)


def _clear(state: SymbolicState, name: str) -> bool:
    return all(p != name for p in state.parents.values())


def _mode_weights(grasp_modes: dict, verb: str) -> tuple[list[str], np.ndarray] | None:
    """``(modes, probabilities)`` of ``verb`` under a :func:`random_sequence` ``grasp_modes`` mix."""
    mix = grasp_modes.get(verb) if any(isinstance(v, dict) for v in grasp_modes.values()) else grasp_modes
    if not mix:
        return None
    for m, w in mix.items():
        if m not in GRASP_MODES:
            raise UserError(f"unknown grasp mode {m!r} in grasp_modes; use one of {', '.join(GRASP_MODES)}")
        if not (float(w) >= 0 and np.isfinite(float(w))):
            raise UserError(f"grasp_modes weight of {m!r} must be a finite number >= 0 (got {w})")
    modes = list(mix)
    w = np.array([float(mix[m]) for m in modes])
    if not w.sum() > 0:
        raise UserError(f"grasp_modes weights of {verb} sum to 0; give one mode a positive weight")
    return modes, w / w.sum()


def draw_grasp_modes(actions: list[Action], rng: np.random.Generator, grasp_modes: dict) -> list[Action]:
    """``actions`` with the grasp mode of every pick and handover drawn from ``grasp_modes``:
    weights per mode (``{"top": 2, "side": 1}``, for picks and handovers alike) or per verb
    (``{"pick": {...}, "handover": {...}}``; a verb left out keeps ``top``).  One draw per pick
    and handover, in sequence order."""
    per = {v: _mode_weights(grasp_modes, v) for v in ("pick", "handover")}
    out = []
    for a in actions:
        mw = per.get(a.kind)
        if mw is not None:
            a = replace(a, grasp=mw[0][int(rng.choice(len(mw[0]), p=mw[1]))])
        out.append(a)
    return out


def random_sequence(scene: Scene, length: int, rng: np.random.Generator, goal: str | None = None,
                    handover_weight: float = 1.0, grasp_modes: dict | None = None) -> list[Action]:
    """A symbolically valid sequence of exactly ``length`` actions (see the module docstring).

    ``grasp_modes`` (None: every grasp ``top``, today's draw, byte for byte): a mode mix for
    :func:`draw_grasp_modes`, drawn from ``rng`` after the sequence (so the sequence is the same)."""
    if len(scene.robots) < 1:
        raise UserError("scene has no robot; add one to its 'robots' list")
    check_sequence_length(int(length), "random sequence length")
    parts = _compositions(length, rng, handover_weight)
    # an odd length needs one 3-action move: a handover move, or (with probability
    # LONE_PICK_P) two-action moves followed by a final lone pick (the object stays held)
    lone_pick = False
    if length % 2 == 1 and rng.random() < LONE_PICK_P:
        parts = [2] * (length // 2) + [1]
        lone_pick = True
    if any(p == 3 for p in parts) and len(scene.robots) < 2:  # no handover with one robot: a lone pick instead
        parts = [2] * (length // 2) + [1] * (length % 2)
    goal = goal or GOAL_TYPES[rng.integers(len(GOAL_TYPES))]
    if goal not in GOAL_TYPES:
        raise UserError(f"unknown goal type {goal!r}; use one of {', '.join(GOAL_TYPES)}")
    robots = [r.name for r in scene.robots]
    blocks = [o.name for o in scene.objects if o.kind == "block"]
    obstacles = [o.name for o in scene.objects if o.kind == "obstacle"]
    tables = [t.name for t in scene.tables]
    pads = tables[1:] or tables
    state = initial_state(scene)
    loc = {o.name: np.array(scene.object_start_world(o.name)[:2]) for o in scene.objects}
    base_xy = {r.name: np.array([r.x, r.y]) for r in scene.robots}

    def loc_of(s: str) -> np.ndarray:
        if s in loc:
            return loc[s]
        t = scene.table(s)
        return np.array([t.x, t.y]) if s != tables[0] else None

    def choose(xy, exclude: str | None = None) -> str:
        cands = [r for r in robots if r != exclude]
        if xy is not None and rng.random() < NEAR_ROBOT_P:
            return min(cands, key=lambda r: float(np.linalg.norm(base_xy[r] - xy)))
        return cands[rng.integers(len(cands))]

    actions: list[Action] = []
    tower_top: str | None = None
    order = list(rng.permutation(blocks)) if blocks else []
    for i, n in enumerate(parts):
        if goal == "obstacle" and i == 0 and obstacles:
            o = obstacles[rng.integers(len(obstacles))]
            s = tables[0] if rng.random() < 0.5 else pads[rng.integers(len(pads))]
        else:
            movable = [b for b in order if _clear(state, b) and b != tower_top]
            if not movable:
                movable = [b for b in blocks if _clear(state, b)] or [o.name for o in scene.objects]
            o = movable[0] if goal in ("tower", "obstacle") else movable[rng.integers(len(movable))]
            order = [b for b in order if b != o] + [o]
            if goal in ("tower", "obstacle"):
                if tower_top is None or not _clear(state, tower_top) or tower_top == o:
                    s = pads[rng.integers(len(pads))] if rng.random() < 0.8 else tables[0]
                else:
                    s = tower_top
                tower_top = o
            else:
                cands = [t for t in tables] + [b for b in blocks if b != o and _clear(state, b)]
                s = cands[rng.integers(len(cands))]
        r = choose(loc[o])
        if n == 2 and rng.random() < NEAR_ROBOT_P:
            # keep the placement within the acting robot's reach when the symbolic goal allows it
            def reachable(x: str) -> bool:
                xy = loc_of(x)
                return xy is None or float(np.linalg.norm(xy - base_xy[r])) <= TARGET_REACH

            if not reachable(s):
                alts = [t for t in tables if reachable(t)]
                alts += [b for b in blocks if b != o and _clear(state, b) and reachable(b)]
                if alts:
                    s = alts[rng.integers(len(alts))]
                    if goal in ("tower", "obstacle"):
                        tower_top = o
        move = [Action("pick", r, o)]
        if n == 1:
            pass
        elif n == 3:
            w = choose(loc_of(s), exclude=r)
            move.append(Action("handover", r, o, w))
            move.append(Action("place", w, o, s))
            loc[o] = 0.5 * (base_xy[r] + base_xy[w])
        else:
            move.append(Action("place", r, o, s))
        if n > 1 and loc_of(s) is not None:
            loc[o] = loc_of(s).copy()
        for a in move:
            state = apply(state, a, scene)
        actions.extend(move)
    if grasp_modes is not None:
        actions = draw_grasp_modes(actions, rng, grasp_modes)
    simulate(scene, actions)
    return actions


# ----------------------------------------------------------------------------------------
# Random scenes
# ----------------------------------------------------------------------------------------
def _jittered_robot(rng: np.random.Generator, i: int, x: float, y: float, yaw: float, z: float) -> Robot:
    """Robot ``r<i>`` at ``x`` and at ``y``, ``yaw`` jittered (in that order) by :data:`ROBOT_XY_JITTER`
    and :data:`ROBOT_YAW_JITTER`."""
    return Robot(name=f"r{i}", x=x, y=float(y + rng.uniform(-ROBOT_XY_JITTER, ROBOT_XY_JITTER)), z=z,
                 yaw=float(yaw + rng.uniform(-ROBOT_YAW_JITTER, ROBOT_YAW_JITTER)))


def _random_robot_layout(rng: np.random.Generator, n: int, z: float) -> list[Robot]:
    """``robot_layout="random"``: whole layouts are drawn (4 draws per robot: side, x, y jitter,
    yaw jitter) until every pair keeps :data:`ROBOT_MIN_SEPARATION` and, on opposite sides,
    :data:`ROBOT_FACING_MIN_DX` (about 41 % of 2-robot and 4 % of 3-robot draws pass)."""
    for _ in range(MAX_SAMPLING_TRIES):
        robots, sides = [], []
        for i in range(n):
            side = int(rng.integers(len(ROBOT_SIDES)))
            sy, syaw = ROBOT_SIDES[side]
            robots.append(_jittered_robot(rng, i, float(rng.uniform(*ROBOT_RANDOM_X)), sy, syaw, z))
            sides.append(side)
        if all(math.hypot(a.x - b.x, a.y - b.y) >= ROBOT_MIN_SEPARATION
               and (sa == sb or abs(a.x - b.x) >= ROBOT_FACING_MIN_DX)
               for i, (a, sa) in enumerate(zip(robots, sides)) for b, sb in zip(robots[:i], sides[:i])):
            return robots
    raise UserError(f"random_scene: could not lay out {n} robots >= {ROBOT_MIN_SEPARATION:g} m apart after "
                    f"{MAX_SAMPLING_TRIES} tries; use fewer robots")


def random_scene(
    rng: np.random.Generator | int | None = None,
    n_robots: int = 2,
    n_blocks: int = 3,
    n_obstacles: int = 2,
    n_pads: int = 2,
    *,
    seed: int | None = None,
    robot_layout: str = "slots",
) -> Scene:
    """Sample a random benchmark scene (deterministic given the generator state / seed).

    ``rng`` may be a :class:`numpy.random.Generator` or an int seed; alternatively pass
    ``seed=``.  Layout (metres, radians; all ranges are module constants):

    * Main table ``"table"``: nominal 2.3 x 1.24 x 0.1 (:data:`MAIN_TABLE_SIZE`), sx and sy
      each scaled by U(0.95, 1.05) (:data:`MAIN_TABLE_SIZE_JITTER`), top at z = 0.6
      (:data:`MAIN_TABLE_TOP_Z`), centred at the origin, yaw 0.
    * Goal pads ``"pad0"``, ...: tables of 0.2 x 0.2 x 0.04 (:data:`PAD_SIZE`) standing on
      the main table (top_z = 0.64); centres uniform in the workspace rectangle
      x in [-0.85, 0.85], y in [-0.15, 0.45] (:data:`WORKSPACE_X`, :data:`WORKSPACE_Y`), yaw
      uniform in [-pi, pi] (:data:`PAD_YAW_RANGE`).
    * Robots ``"r0"``, ``"r1"`` at (-0.4, -0.3) and (0.4, -0.3), yaw pi/2 (facing +y); ``"r2"``
      at (0, 0.45), yaw -pi/2 (:data:`ROBOT_SLOTS`); x, y jittered by U(-0.05, 0.05)
      (:data:`ROBOT_XY_JITTER`), yaw by U(-0.1, 0.1) (:data:`ROBOT_YAW_JITTER`); z = 0.6.
      At most 3 robots (:data:`MAX_ROBOTS`).  With ``robot_layout="random"`` each robot
      instead takes a side of the table uniformly (near: y = -0.3, yaw pi/2; far: y = 0.45,
      yaw -pi/2; :data:`ROBOT_SIDES`) and x ~ U(-0.6, 0.6) (:data:`ROBOT_RANDOM_X`), with the
      same jitter, the whole layout resampled until every two bases are >= 0.6 m apart
      (:data:`ROBOT_MIN_SEPARATION`) and two robots on opposite sides are >= 0.3 m apart in x
      (:data:`ROBOT_FACING_MIN_DX`: their arms at home would touch); draws per try are fixed
      (side, x, y jitter, yaw jitter).
    * Blocks ``"b0"``, ...: nominal 0.06 x 0.15 x 0.09 (:data:`BLOCK_SIZE`), each dimension
      scaled by U(0.9, 1.1) (:data:`BLOCK_SIZE_JITTER`), sx capped at 0.066
      (:data:`BLOCK_MAX_SX`) so the 0.08 m finger span grasps across x.
    * Obstacles ``"o0"``, ...: sx = 0.06, sy ~ U(0.25, 0.35), sz ~ U(0.15, 0.22).
    * Object starts: on the main table, centres uniform in the workspace rectangle, yaw
      uniform in [-pi, pi] (:data:`OBJECT_YAW_RANGE`).

    Pads, obstacles and blocks are placed in that order by rejection sampling: each
    footprint must lie on the main table top, keep >= 0.02 m (:data:`FOOTPRINT_CLEARANCE`)
    from every previously placed footprint (pads, objects), and keep
    >= 0.15 m (:data:`ROBOT_BASE_KEEPOUT`) + clearance from every robot base centre.  After
    :data:`MAX_SAMPLING_TRIES` failed tries for one item a :class:`UserError` is raised.
    """
    if seed is not None:
        if rng is not None:
            raise UserError("random_scene: pass either rng or seed, not both")
        rng = seed
    if rng is None or isinstance(rng, (int, np.integer)):
        if rng is not None and isinstance(rng, bool):
            raise UserError("random_scene: seed must be an int")
        rng = np.random.default_rng(rng)
    if not isinstance(rng, np.random.Generator):
        raise UserError(f"random_scene: rng must be a numpy Generator or an int seed (got {type(rng).__name__})")
    for label, n, hi in (
        ("n_robots", n_robots, MAX_ROBOTS),
        ("n_blocks", n_blocks, None),
        ("n_obstacles", n_obstacles, None),
        ("n_pads", n_pads, None),
    ):
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 0:
            raise UserError(f"random_scene: {label} must be a non-negative integer (got {n!r})")
        if hi is not None and n > hi:
            raise UserError(f"random_scene: {label}={n} is not supported (at most {hi} robot base slots); use {hi} or fewer")

    j = MAIN_TABLE_SIZE_JITTER
    main = Table(
        name=MAIN_TABLE_NAME,
        x=0.0,
        y=0.0,
        yaw=0.0,
        size=(
            float(MAIN_TABLE_SIZE[0] * rng.uniform(1 - j, 1 + j)),
            float(MAIN_TABLE_SIZE[1] * rng.uniform(1 - j, 1 + j)),
            float(MAIN_TABLE_SIZE[2]),
        ),
        top_z=float(MAIN_TABLE_TOP_Z),
    )

    if robot_layout not in ROBOT_LAYOUTS:
        raise UserError(f"random_scene: unknown robot_layout {robot_layout!r}; use one of {', '.join(ROBOT_LAYOUTS)}")
    if robot_layout == "slots":
        robots = [_jittered_robot(rng, i, float(sx + rng.uniform(-ROBOT_XY_JITTER, ROBOT_XY_JITTER)), sy, syaw,
                                  main.top_z) for i, (sx, sy, syaw) in enumerate(ROBOT_SLOTS[:n_robots])]
    else:
        robots = _random_robot_layout(rng, n_robots, main.top_z)

    placed: list[tuple[float, float, float, float, float]] = []
    table_fp = main.footprint()

    def sample(sx: float, sy: float, yaw_range: tuple[float, float], what: str) -> tuple[float, float, float]:
        for _ in range(MAX_SAMPLING_TRIES):
            x = float(rng.uniform(*WORKSPACE_X))
            y = float(rng.uniform(*WORKSPACE_Y))
            yaw = float(rng.uniform(*yaw_range))
            fp = (x, y, yaw, sx, sy)
            if not all(point_in_rect(table_fp, cx, cy) for cx, cy in rect_corners(x, y, yaw, sx, sy)):
                continue
            if any(rects_overlap(fp, q, FOOTPRINT_CLEARANCE) for q in placed):
                continue
            if any(
                rect_circle_distance(fp, r.x, r.y) < ROBOT_BASE_KEEPOUT + FOOTPRINT_CLEARANCE for r in robots
            ):
                continue
            placed.append(fp)
            return x, y, yaw
        raise UserError(
            f"random_scene: could not place {what} without overlaps after {MAX_SAMPLING_TRIES} tries; "
            "use fewer pads/blocks/obstacles"
        )

    pads = []
    for i in range(n_pads):
        x, y, yaw = sample(PAD_SIZE[0], PAD_SIZE[1], PAD_YAW_RANGE, f"pad{i}")
        pads.append(
            Table(name=f"pad{i}", x=x, y=y, yaw=yaw, size=tuple(float(v) for v in PAD_SIZE), top_z=main.top_z + PAD_SIZE[2])  # type: ignore[arg-type]
        )

    # Sizes first (fixed number of draws per object), then poses, obstacles before blocks.
    bj = BLOCK_SIZE_JITTER
    block_sizes = []
    for _ in range(n_blocks):
        s = [float(BLOCK_SIZE[k] * rng.uniform(1 - bj, 1 + bj)) for k in range(3)]
        s[0] = min(s[0], BLOCK_MAX_SX)
        block_sizes.append(tuple(s))
    obstacle_sizes = [
        (float(OBSTACLE_SX), float(rng.uniform(*OBSTACLE_SY_RANGE)), float(rng.uniform(*OBSTACLE_SZ_RANGE)))
        for _ in range(n_obstacles)
    ]
    obstacles = []
    for i, s in enumerate(obstacle_sizes):
        start = sample(s[0], s[1], OBJECT_YAW_RANGE, f"o{i}")
        obstacles.append(Object(name=f"o{i}", kind="obstacle", size=s, parent=main.name, start=start))  # type: ignore[arg-type]
    blocks = []
    for i, s in enumerate(block_sizes):
        start = sample(s[0], s[1], OBJECT_YAW_RANGE, f"b{i}")
        blocks.append(Object(name=f"b{i}", kind="block", size=s, parent=main.name, start=start))  # type: ignore[arg-type]

    scene = Scene(tables=(main, *pads), robots=tuple(robots), objects=(*blocks, *obstacles))
    scene.validate()
    return scene


# ----------------------------------------------------------------------------------------
# One seeded instance
# ----------------------------------------------------------------------------------------
def instance(rng: np.random.Generator | int, robots: int = 2, blocks: int = 3, obstacles: int = 2,
             length: int | tuple[int, int] = (4, 7), robot_layout: str = "slots",
             handover_weight: float = 1.0, grasp_modes: dict | None = None) -> tuple[Scene, list[Action]]:
    """A random ``(scene, actions)`` pair: the scene, then (for a ``length`` range) the sequence
    length uniform in ``[lo, hi]``, then the sequence, all drawn from one generator in that order.

    The defaults are Train's size (2 robots, 3 blocks, 2 obstacles, 4-7 actions).  Dataset
    generation (with a split's spec), ``bench solve`` / ``bench extract`` and the CLI's random
    instances all draw through here, so an instance seed means the same instance everywhere.
    ``grasp_modes``: the grasp-mode mix of :func:`random_sequence` (None: all ``top``, today's draw).
    """
    rng = np.random.default_rng(rng) if not isinstance(rng, np.random.Generator) else rng
    sc = random_scene(rng, n_robots=robots, n_blocks=blocks, n_obstacles=obstacles, robot_layout=robot_layout)
    n = int(length) if isinstance(length, (int, np.integer)) else int(rng.integers(length[0], length[1] + 1))
    return sc, random_sequence(sc, n, rng, handover_weight=handover_weight, grasp_modes=grasp_modes)

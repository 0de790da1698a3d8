"""Random "interesting" high-level action sequences (symbolically valid by construction).

A sequence is a list of *moves*; a move carries one object to a new support and leaves every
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
itself is decided by the NLP.  Every generated sequence is validated with :func:`fnlp_bench.actions.simulate`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .actions import Action, SymbolicState, apply, initial_state, simulate
from .errors import UserError
from .scene import Scene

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


def random_sequence(scene: Scene, length: int, rng: np.random.Generator, goal: str | None = None,
                    handover_weight: float = 1.0) -> list[Action]:
    """A symbolically valid sequence of exactly ``length`` actions (see the module docstring)."""
    if len(scene.robots) < 1:
        raise UserError("scene has no robot; add one to its 'robots' list")
    parts = _compositions(length, rng, handover_weight)
    # an odd length needs one 3-action move: a handover move, or (with probability
    # LONE_PICK_P) two-action moves followed by a final lone pick (the object stays held)
    lone_pick = False
    if length % 2 == 1 and rng.random() < LONE_PICK_P:
        parts = [2] * (length // 2) + [1]
        lone_pick = True
    if any(p == 3 for p in parts) and len(scene.robots) < 2:
        parts = [2] * (length // 2) if length % 2 == 0 else parts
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
    simulate(scene, actions)
    return actions

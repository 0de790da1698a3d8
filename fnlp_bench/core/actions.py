"""Symbolic actions (pick / place / handover), their text form, and symbolic simulation.

Text form, one action per line::

    pick r0 b1            # robot r0 picks object b1 (top grasp)
    pick r0 b1 side       # ... with a side grasp
    place r0 b1 pad0      # robot r0 places b1 on support pad0 (a table, pad or object)
    handover r0 r1 b1     # robot r0 hands b1 to robot r1 (order: from_robot to_robot obj)
    handover r0 r1 b1 flip  # ... r1 takes it with the pi-rotated top grasp

An optional last token of ``pick`` and ``handover`` names the grasp mode of the robot that takes
the object (:data:`GRASP_MODES`: ``top``, the default and written as nothing, ``flip``, ``side``,
``side-flip``; see ``docs/formulation.md`` §1, §3.3).  The giver of a handover keeps its grasp.

A :class:`SymbolicState` records, for every object, its parent entity (a table, the robot
holding it, or the object it rests on) and, for every robot, the object it holds.  Keyframe
0 is the scene's start; action ``k`` (1-based "step k") produces keyframe ``k``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

from fnlp_bench.core.geometry import DEFAULT_GRASP, GRASP_MODES
from fnlp_bench.core.limits import check_sequence_length
from fnlp_bench.core.scene import Scene
from fnlp_bench.errors import UserError, suggest

__all__ = [
    "ACTION_KINDS",
    "GRASP_MODES",
    "DEFAULT_GRASP",
    "Action",
    "InvalidAction",
    "SymbolicState",
    "parse_action",
    "parse_actions",
    "load_actions",
    "format_actions",
    "initial_state",
    "apply",
    "simulate",
    "next_grasp_modes",
    "valid_actions",
    "is_applicable",
    "successor",
    "check_action_names",
]

#: Verb -> number of name arguments in the text form.
ACTION_KINDS: dict[str, int] = {"pick": 2, "place": 3, "handover": 3}
_USAGE = {
    "pick": "pick ROBOT OBJECT [GRASP]",
    "place": "place ROBOT OBJECT SUPPORT",
    "handover": "handover FROM_ROBOT TO_ROBOT OBJECT [GRASP]",
}


@dataclass(frozen=True)
class Action:
    """One symbolic action.

    ``robot`` is the acting robot (for a handover: the giving robot); ``target`` is the
    support for ``place`` (table/pad or object name) and the receiving robot for
    ``handover``; it is ``None`` for ``pick``.  ``grasp``: the grasp mode of the robot that takes
    the object (``pick``, the receiver of a ``handover``; :data:`GRASP_MODES`); ``top`` for ``place``.
    """

    kind: str
    robot: str
    obj: str
    target: str | None = None
    grasp: str = DEFAULT_GRASP

    def __post_init__(self) -> None:
        if self.kind not in ACTION_KINDS:
            raise UserError(f"unknown action kind {self.kind!r}{suggest(str(self.kind), ACTION_KINDS)}")
        if self.grasp not in GRASP_MODES:
            raise UserError(f"unknown grasp mode {self.grasp!r}{suggest(str(self.grasp), GRASP_MODES)}")
        if self.kind == "place" and self.grasp != DEFAULT_GRASP:
            raise UserError(f"place takes no grasp mode (got {self.grasp!r}); use '{_USAGE['place']}'")
        if self.kind == "pick" and self.target is not None:
            raise UserError(f"pick takes no target (got target={self.target!r}); use '{_USAGE['pick']}'")
        if self.kind != "pick" and not self.target:
            raise UserError(f"{self.kind} needs a target; use '{_USAGE[self.kind]}'")

    def __str__(self) -> str:
        mode = "" if self.grasp == DEFAULT_GRASP else f" {self.grasp}"
        if self.kind == "pick":
            return f"pick {self.robot} {self.obj}{mode}"
        if self.kind == "place":
            return f"place {self.robot} {self.obj} {self.target}"
        return f"handover {self.robot} {self.target} {self.obj}{mode}"

    @property
    def robots(self) -> tuple[str, ...]:
        """Robots involved (giver first for a handover)."""
        return (self.robot,) if self.kind != "handover" else (self.robot, str(self.target))


class InvalidAction(UserError):
    """An action that is not symbolically applicable; ``reason`` says why.

    ``step`` (1-based, set by :func:`simulate`) and ``action`` locate it in a sequence.
    """

    def __init__(self, reason: str, action: Action | None = None, step: int | None = None) -> None:
        self.reason = reason
        self.action = action
        self.step = step
        prefix = ""
        if step is not None:
            prefix = f"step {step} "
        if action is not None:
            prefix += f"'{action}': "
        elif prefix:
            prefix = prefix.rstrip() + ": "
        super().__init__(prefix + reason)


# ----------------------------------------------------------------------------------------
# Parsing
# ----------------------------------------------------------------------------------------
def _check_name(scene: Scene, name: str, want: tuple[str, ...], role: str) -> None:
    """Check that ``name`` is an entity of one of the kinds in ``want`` ('table', 'robot', 'object')."""
    groups = (("table", scene.table_names), ("robot", scene.robot_names), ("object", scene.object_names))
    if any(name in names for kind, names in groups if kind in want):
        return
    pool = [n for kind, names in groups if kind in want for n in names]
    label = " or ".join(want)
    if name in scene.names:
        kind = scene.kind_of(name)
        raise UserError(f"{role} {name!r} is {'an' if kind == 'object' else 'a'} {kind}, not a {label}")
    raise UserError(f"unknown {label} {name!r}{suggest(name, pool)}")


def check_action_names(action: Action, scene: Scene) -> None:
    """Raise UserError if the names in ``action`` do not exist in ``scene`` with the right role."""
    _check_name(scene, action.robot, ("robot",), "robot")
    _check_name(scene, action.obj, ("object",), "object")
    if action.kind == "place":
        _check_name(scene, str(action.target), ("table", "object"), "support")
    elif action.kind == "handover":
        _check_name(scene, str(action.target), ("robot",), "receiving robot")


def parse_action(text: str, scene: Scene | None = None) -> Action:
    """Parse ``"pick r0 b1 [GRASP]"`` / ``"place r0 b1 pad0"`` / ``"handover r0 r1 b1 [GRASP]"``.

    With ``scene`` the names are checked (UserError with a did-you-mean suggestion).
    Text after ``#`` is ignored.
    """
    tokens = text.split("#", 1)[0].split()
    if not tokens:
        raise UserError("empty action; expected one of: " + ", ".join(f"'{u}'" for u in _USAGE.values()))
    verb, args = tokens[0].lower(), tokens[1:]
    if verb not in ACTION_KINDS:
        raise UserError(f"unknown action {tokens[0]!r}{suggest(verb, ACTION_KINDS)} (verbs: pick, place, handover)")
    mode = DEFAULT_GRASP
    if verb != "place" and len(args) == ACTION_KINDS[verb] + 1:
        mode = args[-1].lower()
        args = args[:-1]
        if mode not in GRASP_MODES:
            raise UserError(f"'{' '.join(tokens)}': unknown grasp mode {mode!r}{suggest(mode, GRASP_MODES)};"
                            f" use '{_USAGE[verb]}'")
    if len(args) != ACTION_KINDS[verb]:
        raise UserError(
            f"'{' '.join(tokens)}': {verb} takes {ACTION_KINDS[verb]} names, got {len(args)}; use '{_USAGE[verb]}'"
        )
    if verb == "pick":
        action = Action("pick", args[0], args[1], grasp=mode)
    elif verb == "place":
        action = Action("place", args[0], args[1], args[2])
    else:
        action = Action("handover", args[0], args[2], args[1], grasp=mode)
    if scene is not None:
        try:
            check_action_names(action, scene)
        except UserError as e:
            raise UserError(f"'{action}': {e}") from None
    return action


def parse_actions(text: str, scene: Scene | None = None) -> list[Action]:
    """Parse one action per line; blank lines and ``#`` comments are ignored.

    Errors are prefixed with ``line N:`` (1-based line number in ``text``).  At most
    :data:`~fnlp_bench.core.limits.MAX_ACTIONS` actions (counted before parsing).
    """
    check_sequence_length(sum(1 for line in text.splitlines() if line.split("#", 1)[0].strip()))
    out: list[Action] = []
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.split("#", 1)[0].strip():
            continue
        try:
            out.append(parse_action(line, scene))
        except UserError as e:
            raise UserError(f"line {n}: {e}") from None
    return out


def load_actions(path: str | Path, scene: Scene | None = None) -> list[Action]:
    """Read an action file (see :func:`parse_actions`); errors name ``path:line``."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise UserError(f"action file {str(p)!r} not found; check the path") from None
    except OSError as e:
        raise UserError(f"cannot read action file {str(p)!r}: {e.strerror}") from None
    try:
        return parse_actions(text, scene)
    except UserError as e:
        raise UserError(f"{p}: {e}") from None


def format_actions(actions: Iterable[Action]) -> str:
    """The text form of a sequence (one action per line, trailing newline)."""
    return "".join(f"{a}\n" for a in actions)


# ----------------------------------------------------------------------------------------
# Symbolic state
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SymbolicState:
    """Symbolic keyframe state.

    ``parents`` maps every object to its parent entity: a table (resting on it), a robot
    (held by it) or another object (resting on it).  ``holding`` maps every robot to the
    object it holds, or ``None``.  Treat both dicts as read-only; the state is hashable.
    """

    parents: dict[str, str] = field(default_factory=dict)
    holding: dict[str, str | None] = field(default_factory=dict)

    def __hash__(self) -> int:
        return hash((frozenset(self.parents.items()), frozenset(self.holding.items())))

    def held_by(self, obj: str) -> str | None:
        """The robot holding ``obj``, or None."""
        for r, o in self.holding.items():
            if o == obj:
                return r
        return None

    def on_top_of(self, name: str) -> list[str]:
        """Objects whose parent is ``name`` (in ``parents`` order)."""
        return [o for o, p in self.parents.items() if p == name]

    def is_clear(self, name: str) -> bool:
        """True when no object rests on ``name``."""
        return not any(p == name for p in self.parents.values())

    def support_chain(self, obj: str) -> list[str]:
        """Parents of ``obj`` from the immediate one down to a table or robot."""
        chain: list[str] = []
        cur = obj
        while cur in self.parents and len(chain) <= len(self.parents):
            cur = self.parents[cur]
            chain.append(cur)
        return chain


def initial_state(scene: Scene) -> SymbolicState:
    """Keyframe 0: every object on its start table, every robot empty-handed."""
    return SymbolicState(
        parents={o.name: o.parent for o in scene.objects},
        holding={r.name: None for r in scene.robots},
    )


def _holds_text(state: SymbolicState, robot: str) -> str:
    h = state.holding.get(robot)
    return "it holds nothing" if h is None else f"it holds {h}"


def _why_not(state: SymbolicState, action: Action, scene: Scene, names: bool = True) -> str | None:
    """Reason why ``action`` is not applicable in ``state`` (None if it is).  ``names=False``
    skips the name check (for actions built from the scene's own names)."""
    if names:
        try:
            check_action_names(action, scene)
        except UserError as e:
            return str(e)
    r, o = action.robot, action.obj
    if action.kind == "pick":
        if state.holding[r] is not None:
            return f"{r} already holds {state.holding[r]}; place or hand it over first"
        holder = state.held_by(o)
        if holder is not None:
            return f"{o} is already held by {holder}; use 'handover {holder} {r} {o}' instead"
        above = state.on_top_of(o)
        if above:
            return f"{o} is not clear ({above[0]} is on top of it); move {above[0]} first"
        return None
    if state.holding[r] != o:
        holder = state.held_by(o)
        fix = f"pick {o} first" if holder is None else f"{o} is held by {holder}"
        return f"{r} does not hold {o} ({_holds_text(state, r)}); {fix}"
    if action.kind == "place":
        s = str(action.target)
        if s == o:
            return f"cannot place {o} on itself; choose another support"
        if s in state.parents:  # an object
            holder = state.held_by(s)
            if holder is not None:
                return f"support {s} is held by {holder}; place {s} first"
            above = state.on_top_of(s)
            if above:
                return f"support {s} is not clear ({above[0]} is on top of it); choose a clear support"
            if o in state.support_chain(s):
                return f"support {s} rests on {o}; cannot place {o} on top of its own stack"
        return None
    w = str(action.target)
    if w == r:
        return f"cannot hand {o} over from {r} to itself; choose another receiving robot"
    if state.holding[w] is not None:
        return f"receiving robot {w} already holds {state.holding[w]}; it must place it first"
    return None


def apply(state: SymbolicState, action: Action, scene: Scene) -> SymbolicState:
    """Successor state of ``action``; raise :class:`InvalidAction` (with the reason) if not applicable.

    * ``pick r o``: ``r`` holds nothing; ``o`` is a block, not held, with nothing on top.
    * ``place r o s``: ``r`` holds ``o``; ``s`` is a table or an object, ``s != o``, not
      held, clear (if an object) and not (transitively) resting on ``o``.
    * ``handover r w o``: ``r`` holds ``o``; ``w`` is another robot holding nothing.
    """
    reason = _why_not(state, action, scene)
    if reason is not None:
        raise InvalidAction(reason, action)
    return successor(state, action)


def successor(state: SymbolicState, action: Action) -> SymbolicState:
    """The state after ``action``, which must be applicable in ``state`` (not checked: for actions
    that :func:`valid_actions` returned; :func:`apply` checks, then calls this)."""
    parents = dict(state.parents)
    holding = dict(state.holding)
    r, o = action.robot, action.obj
    if action.kind == "pick":
        parents[o] = r
        holding[r] = o
    elif action.kind == "place":
        parents[o] = str(action.target)
        holding[r] = None
    else:
        w = str(action.target)
        parents[o] = w
        holding[r] = None
        holding[w] = o
    return SymbolicState(parents=parents, holding=holding)


def is_applicable(state: SymbolicState, action: Action, scene: Scene) -> bool:
    """True when :func:`apply` would accept ``action``."""
    return _why_not(state, action, scene) is None


def next_grasp_modes(modes: dict[str, str], action: Action) -> dict[str, str]:
    """The grasp mode of every held object after ``action``, from ``modes`` before it (object ->
    mode; a pick and the receiver of a handover set the object's mode, a place drops it)."""
    m = dict(modes)
    if action.kind == "place":
        m.pop(action.obj, None)
    else:
        m[action.obj] = action.grasp
    return m


def simulate(
    scene: Scene, actions: Iterable[Action], state: SymbolicState | None = None
) -> list[SymbolicState]:
    """States of all keyframes: ``[start, after action 1, ..., after action n]``.

    Raises :class:`InvalidAction` with a message like
    ``step 3 'place r0 b2 b1': r0 does not hold b2 (it holds nothing); pick b2 first``
    (steps are 1-based: step k produces keyframe k).
    """
    states = [initial_state(scene) if state is None else state]
    for k, a in enumerate(actions, start=1):
        try:
            states.append(apply(states[-1], a, scene))
        except InvalidAction as e:
            raise InvalidAction(e.reason, a, step=k) from None
    return states


def valid_actions(state: SymbolicState, scene: Scene) -> list[Action]:
    """Every symbolically applicable next action, in a deterministic order.

    Per robot (scene order): if empty-handed, ``pick`` of every clear, unheld block; if
    holding ``o``, ``place`` on every table/pad and every clear unheld object other than
    ``o``, then ``handover`` to every other empty-handed robot.
    """
    out: list[Action] = []
    for r in scene.robot_names:  # the actions are built from the scene's names: no name check
        held = state.holding.get(r)
        if held is None:
            for o in scene.objects:
                a = Action("pick", r, o.name)
                if _why_not(state, a, scene, names=False) is None:
                    out.append(a)
            continue
        for s in (*scene.table_names, *scene.object_names):
            a = Action("place", r, held, s)
            if _why_not(state, a, scene, names=False) is None:
                out.append(a)
        for w in scene.robot_names:
            a = Action("handover", r, held, w)
            if _why_not(state, a, scene, names=False) is None:
                out.append(a)
    return out


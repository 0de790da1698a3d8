"""Candidate action sequences that reach a goal symbolically, shortest first: an iterative-deepening
depth-first search over :class:`~fnlp_bench.core.SymbolicState` with an admissible bound, and a
hook that kills a prefix (and with it every extension) when the conflict database says so.

Action space (documented in docs/planning.md): :func:`~fnlp_bench.core.valid_actions` (every robot
in scene order: picks of clear objects, places, handovers), with places on an OBJECT restricted to
the goal's object supports (stacking on another object is never needed for an ``on`` goal); each
pick and handover once per grasp mode of ``grasp_modes`` (default ``top`` only), in that order.
Order: by length, then depth-first in that action order (a fixed tie-break).  A sequence of length ``L`` is
a candidate when its last state satisfies the goal; an iteration with bound ``L`` yields exactly the
candidates of length ``L``.  Bound: ``depth + h(state) <= L`` with ``h`` (:func:`lower_bound`) a
lower bound on the actions still needed, so no candidate is lost.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Iterator, Sequence

from fnlp_bench.core.actions import GRASP_MODES, Action, SymbolicState, initial_state, successor, valid_actions
from fnlp_bench.core.geometry import DEFAULT_GRASP
from fnlp_bench.core.goals import Goal
from fnlp_bench.core.scene import Scene
from fnlp_bench.errors import UserError

__all__ = ["lower_bound", "actions_from", "CandidateSearch", "SearchStats", "check_grasp_modes"]

TOP_ONLY: tuple[str, ...] = (DEFAULT_GRASP,)


def lower_bound(goal: Goal, state: SymbolicState) -> int:
    """Actions still needed, at least: each unsatisfied goal object needs a place (and a pick if no
    robot holds it); each other object resting on an unsatisfied goal object or on an unsatisfied
    goal's OBJECT support (a table takes any number) needs a pick and a place."""
    unsat = goal.unsatisfied(state)
    goal_objs = {r.obj for r in unsat}
    h = 0
    for r in unsat:
        h += 1 if state.held_by(r.obj) is not None else 2
    blockers: set[str] = set()
    for r in unsat:
        # a table holds any number of objects: only an object support must be cleared
        names = (r.obj, r.support) if r.support in state.parents else (r.obj,)
        for name in names:
            for x in state.on_top_of(name):
                if x not in goal_objs and x != r.obj:
                    blockers.add(x)
    return h + 2 * len(blockers)


def check_grasp_modes(modes: Sequence[str]) -> tuple[str, ...]:
    """``modes`` as a tuple of distinct known grasp modes (one-line :class:`UserError` otherwise)."""
    out = tuple(dict.fromkeys(str(m).strip() for m in modes))
    bad = [m for m in out if m not in GRASP_MODES]
    if bad or not out:
        raise UserError(f"unknown grasp mode(s) {', '.join(map(repr, bad)) or '(none given)'}; use some of "
                        f"{', '.join(GRASP_MODES)}")
    return out


def actions_from(state: SymbolicState, scene: Scene, goal: Goal,
                 grasp_modes: Sequence[str] = TOP_ONLY) -> list[Action]:
    """The planner's applicable actions in ``state`` (module docstring), in a fixed order."""
    supports = set(goal.supports)
    out = []
    for a in valid_actions(state, scene):
        if a.kind == "place":
            if not (a.target in scene.object_names and a.target not in supports):
                out.append(a)
        else:
            out.extend(a if m == a.grasp else replace(a, grasp=m) for m in grasp_modes)
    return out


@dataclass
class SearchStats:
    nodes: int = 0  #: prefixes expanded
    pruned_prefixes: int = 0  #: shorter-than-bound prefixes killed by the conflict database
    candidates: int = 0  #: goal-reaching sequences generated (pruned or yielded)
    pruned_candidates: int = 0  #: goal-reaching sequences killed by the conflict database
    exhausted_lengths: list[int] = field(default_factory=list)  #: bounds whose iteration completed
    stopped: bool = False  #: ``stop()`` said so (a time budget): the search ended early


class CandidateSearch:
    """Iterative deepening from ``lower_bound(start)`` to ``max_length``.

    ``prune(prefix) -> bool`` is asked for every prefix (length >= 1) before it is expanded (at the
    bound: only for goal-reaching ones); True kills it and all its extensions.  :meth:`cut` (after
    a conflict was learned) abandons the current path down to a given length.  ``stop() -> bool``
    (a time budget) is asked before every expansion; True ends the search (``stats.stopped``).
    """

    def __init__(self, scene: Scene, goal: Goal, max_length: int,
                 prune: Callable[[tuple[Action, ...]], bool] | None = None,
                 stop: Callable[[], bool] | None = None, grasp_modes: Sequence[str] = TOP_ONLY) -> None:
        self.scene, self.goal, self.max_length = scene, goal, int(max_length)
        self.grasp_modes = check_grasp_modes(grasp_modes)
        self.prune, self.stop = prune, stop
        self.stats = SearchStats()
        self._cut_to: int | None = None
        self.start = initial_state(scene)

    def cut(self, length: int) -> None:
        """Abandon every prefix on the current path longer than ``length - 1`` (the prefix of
        ``length`` actions is dead; its siblings are not)."""
        self._cut_to = length if self._cut_to is None else min(self._cut_to, length)

    def candidates(self) -> Iterator[tuple[Action, ...]]:
        L0 = lower_bound(self.goal, self.start)
        for L in range(max(L0, 0), self.max_length + 1):
            yield from self._dfs(L)
            if self.stats.stopped:
                return
            self.stats.exhausted_lengths.append(L)

    def _dfs(self, L: int) -> Iterator[tuple[Action, ...]]:
        path: list[Action] = []
        # stack of (state, remaining actions to try at this depth)
        if L == 0:
            if self.goal.satisfied(self.start):
                self.stats.candidates += 1
                yield ()
            return
        first = actions_from(self.start, self.scene, self.goal, self.grasp_modes)
        stack: list[tuple[SymbolicState, list[Action]]] = [(self.start, first)]
        while stack:
            if self._cut_to is not None:  # the prefix of _cut_to actions is dead
                k = self._cut_to
                self._cut_to = None
                while len(path) >= k:
                    self._pop(stack, path)
                if not stack:
                    return
            if self.stop is not None and self.stop():
                self.stats.stopped = True
                return
            state, todo = stack[-1]
            if not todo:
                stack.pop()
                if path:
                    self._pop_path(path)
                continue
            a = todo.pop(0)
            nxt = successor(state, a)  # a is one of actions_from's: applicable
            depth = len(path) + 1
            if depth + lower_bound(self.goal, nxt) > L:
                continue
            if depth == L and not self.goal.satisfied(nxt):
                continue
            path.append(a)
            self.stats.nodes += 1
            prefix = tuple(path)
            if depth == L:
                self.stats.candidates += 1
            if self.prune is not None and self.prune(prefix):
                if depth == L:
                    self.stats.pruned_candidates += 1
                else:
                    self.stats.pruned_prefixes += 1
                self._pop_path(path)
                continue
            if depth == L:
                yield prefix
                if self._cut_to is None:
                    self._pop_path(path)
                else:  # the candidate itself is at the cut depth or deeper: undo it there
                    stack.append((nxt, []))
                continue
            stack.append((nxt, actions_from(nxt, self.scene, self.goal, self.grasp_modes)))

    def _pop_path(self, path: list[Action]) -> None:
        path.pop()

    def _pop(self, stack: list, path: list[Action]) -> None:
        stack.pop()
        self._pop_path(path)

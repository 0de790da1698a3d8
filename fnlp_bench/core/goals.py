"""Planning goals over the symbolic state: their text form, parsing and satisfaction.

Text form, clauses separated by ``,`` / ``;`` / ``and`` / new lines::

    on b0 pad1                 # object b0 rests on support pad1 (a table, a pad or an object)
    on b0 pad1, on b1 b0       # a conjunction
    tower b2 b0 b1 on pad0     # sugar, listed BOTTOM to top: on b2 pad0, on b0 b2, on b1 b0

A goal is a set of ``on`` relations; it holds in a :class:`~fnlp_bench.core.actions.SymbolicState`
when every object's parent is its goal support (other objects may be anywhere).  Parsing applies the
one-line :class:`~fnlp_bench.errors.UserError` rules of actions: unknown names (with a suggestion),
wrong roles, and impossible goals (an object on itself, two supports for one object, two objects on
one object, a cycle) are errors.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from fnlp_bench.core.actions import SymbolicState
from fnlp_bench.core.scene import Scene
from fnlp_bench.errors import UserError, suggest

__all__ = ["On", "Goal", "parse_goal", "GOAL_USAGE"]

GOAL_USAGE = "'on OBJECT SUPPORT', 'tower BOTTOM ... TOP on SUPPORT', joined by ',' or 'and'"


@dataclass(frozen=True, order=True)
class On:
    """``obj`` rests directly on ``support`` (a table or an object)."""

    obj: str
    support: str

    def __str__(self) -> str:
        return f"on {self.obj} {self.support}"


@dataclass(frozen=True)
class Goal:
    """A conjunction of :class:`On` relations (in the order written, duplicates removed)."""

    relations: tuple[On, ...]

    def __str__(self) -> str:
        return ", ".join(str(r) for r in self.relations)

    @property
    def objects(self) -> tuple[str, ...]:
        return tuple(r.obj for r in self.relations)

    @property
    def supports(self) -> tuple[str, ...]:
        return tuple(r.support for r in self.relations)

    def unsatisfied(self, state: SymbolicState) -> list[On]:
        return [r for r in self.relations if state.parents.get(r.obj) != r.support]

    def satisfied(self, state: SymbolicState) -> bool:
        return not self.unsatisfied(state)


def _entity(scene: Scene, name: str, role: str, kinds: tuple[str, ...]) -> None:
    pool = [n for k, names in (("table", scene.table_names), ("object", scene.object_names)) if k in kinds
            for n in names]
    if name in pool:
        return
    if name in scene.names:
        raise UserError(f"{role} {name!r} is a {scene.kind_of(name)}, not a {' or '.join(kinds)}")
    raise UserError(f"unknown {' or '.join(kinds)} {name!r}{suggest(name, pool)}")


def _clause(tokens: list[str], scene: Scene) -> list[On]:
    verb = tokens[0].lower()
    if verb == "on":
        if len(tokens) != 3:
            raise UserError(f"'{' '.join(tokens)}': on takes 2 names, got {len(tokens) - 1}; use 'on OBJECT SUPPORT'")
        _entity(scene, tokens[1], "object", ("object",))
        _entity(scene, tokens[2], "support", ("table", "object"))
        return [On(tokens[1], tokens[2])]
    if verb == "tower":
        if len(tokens) < 4 or tokens[-2].lower() != "on":
            raise UserError(f"'{' '.join(tokens)}': use 'tower BOTTOM ... TOP on SUPPORT' (at least one object)")
        objs, support = tokens[1:-2], tokens[-1]
        for o in objs:
            _entity(scene, o, "object", ("object",))
        _entity(scene, support, "support", ("table", "object"))
        below = [support, *objs[:-1]]
        return [On(o, s) for o, s in zip(objs, below)]
    raise UserError(f"unknown goal {tokens[0]!r}{suggest(verb, ['on', 'tower'])}; use {GOAL_USAGE}")


def parse_goal(text: str, scene: Scene) -> Goal:
    """Parse a goal (module docstring) and check it against ``scene``; UserError if impossible."""
    body = text.split("#", 1)[0]
    parts = [p.split() for p in re.split(r",|;|\n|\band\b", body)]
    parts = [p for p in parts if p]
    if not parts:
        raise UserError(f"empty goal; use {GOAL_USAGE}")
    rels: list[On] = []
    for p in parts:
        try:
            for r in _clause(p, scene):
                if r not in rels:
                    rels.append(r)
        except UserError as e:
            if str(e).startswith("'"):
                raise
            raise UserError(f"'{' '.join(p)}': {e}") from None
    support: dict[str, str] = {}
    below: dict[str, str] = {}
    for r in rels:
        if r.obj == r.support:
            raise UserError(f"impossible goal '{r}': an object cannot rest on itself")
        if r.obj in support:
            raise UserError(f"impossible goal: {r.obj} on both {support[r.obj]} and {r.support}; keep one")
        support[r.obj] = r.support
        if r.support in scene.object_names:
            if r.support in below:
                raise UserError(f"impossible goal: {below[r.support]} and {r.obj} both on object {r.support} "
                                f"(an object holds at most one object); put one elsewhere")
            below[r.support] = r.obj
    for o in support:  # follow supports down: a cycle never reaches a table
        seen, cur = [o], o
        while cur in support:
            cur = support[cur]
            if cur in seen:
                cyc = " on ".join(seen[seen.index(cur):] + [cur])
                raise UserError(f"impossible goal: cycle {cyc}; an object stack must end on a table")
            seen.append(cur)
    return Goal(tuple(rels))

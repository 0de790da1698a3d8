"""The conflict database of the planner: infeasible subgraphs stored in a keyframe-free form, and
the test whether an NLP (or a prefix of one) contains a subgraph equivalent to a stored one.

A conflict is a variable set ``M`` of some NLP with ``G[M]`` infeasible.  Its *pattern* is the set of
constraints of ``G[M]``, each written as ``(signature, ((kind, entity, label), ...))``: the signature
is the constraint's type, subtype, row counts and a canonical form of all its constant parameters
(except the ``_``-prefixed entries the solver caches in them, functions of the others: reference
poses, boxes, table frames, collision masks, parent frames with the robot or object they
read); each variable is its kind (``q`` / ``A`` / ``a``), its entity and the *rank* of its keyframe
among the keyframes of ``M`` (keyframes renamed by order).

An NLP ``G'`` contains the pattern when an order-preserving map of the labels to keyframes of ``G'``
sends every constraint of the pattern to a constraint of ``G'`` with the same signature over the
mapped variables.  This is sound: a constraint's residual is a function of its type, subtype,
parameters and argument values only (a keyframe index enters no formula; the robot base is that of
the ``q`` variable's entity, kept by the map; joint bounds are the same for every ``q``), so the map
carries every assignment of ``G'[M']`` to an assignment of ``G[M]`` with the same residuals, and
``G'[M']`` has at least the constraints of the image.  Ref constraints pin absolute values, but those
values are parameters, part of the signature: a Ref start of ``a[b0, t]`` matches only a Ref start of
``b0`` with the same pose, at any keyframe, which has the same meaning.

Constraints over keyframes ``<= k`` of the NLP of a sequence are those of the NLP of its first ``k``
actions (:func:`fnlp_bench.nlp.build_nlp` reads only the states up to ``t`` and action ``t`` for them),
so a prefix that contains a conflict kills all its extensions; :class:`PrefixIndex` is filled one
keyframe at a time and :meth:`ConflictDB.first_match` asks only for matches that END at the newest
keyframe.

Speed: the database interns every key (signature + entities) to a small int once (its ``keys``;
a :meth:`ConflictDB.new_index` index stores ids), so a match hashes ints, not nested parameter
tuples; and each pattern is filed under one *anchor* key, that of a constraint on its last label.
A match ending at the newest keyframe sends that constraint to one whose newest keyframe is the
newest keyframe, so only patterns whose anchor is among the newest keyframe's keys are tried.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np

from fnlp_bench.nlp import FactoredNLP
from fnlp_bench.nlp.constraints.base import Constraint, Frame

__all__ = ["signature", "Pattern", "PrefixIndex", "ConflictDB", "pattern_of"]


def _freeze(obj: Any, memo: dict[int, Any]) -> Any:
    """A hashable, exact canonical form of a parameter value (arrays by dtype, shape and bytes)."""
    if isinstance(obj, np.ndarray):
        key = id(obj)
        hit = memo.get(key)
        if hit is None or hit[0] is not obj:
            a = np.ascontiguousarray(obj)
            hit = memo[key] = (obj, ("nd", a.dtype.str, a.shape, hashlib.blake2b(a.tobytes(), digest_size=16).digest()))
        return hit[1]
    if isinstance(obj, dict):  # keys with a leading "_" are caches the solver derives from the rest
        return ("d", tuple(sorted((str(k), _freeze(v, memo)) for k, v in obj.items() if not str(k).startswith("_"))))
    if isinstance(obj, (list, tuple)):
        return ("l", tuple(_freeze(v, memo) for v in obj))
    if isinstance(obj, Frame):
        return ("F", obj.kind, obj.arg, _freeze(obj.pose, memo), obj.entity)
    if isinstance(obj, (bool, np.bool_)):
        return ("b", bool(obj))
    if isinstance(obj, (int, np.integer)):
        return ("i", int(obj))
    if isinstance(obj, (float, np.floating)):
        return ("f", float(obj).hex())
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"cannot canonicalise constraint parameter of type {type(obj).__name__}")


def signature(c: Constraint, memo: dict[int, Any] | None = None) -> tuple:
    """Everything that defines a constraint's residual except its variables' identities."""
    return (c.type, c.subtype, c.n_eq, c.n_ineq, _freeze(c.params, {} if memo is None else memo))


def _var_parts(nlp: FactoredNLP, name: str) -> tuple[str, str, int]:
    v = nlp.variable(name)
    return v.kind, v.entity, v.t


@dataclass(frozen=True)
class Pattern:
    """A conflict without keyframes: ``constraints`` = sorted ``(sig, ((kind, entity, label), ...))``;
    ``n_labels`` distinct keyframes; ``variables`` = sorted ``(kind, entity, label)``."""

    constraints: tuple
    variables: tuple
    n_labels: int
    source: str = field(default="", compare=False, hash=False)  # e.g. the actions it was found in

    @property
    def size(self) -> int:
        return len(self.variables)


def pattern_of(nlp: FactoredNLP, conflict: Iterable[str], source: str = "") -> Pattern:
    """The :class:`Pattern` of variable set ``conflict`` of ``nlp`` (all constraints of ``G[conflict]``)."""
    names = list(conflict)
    parts = {n: _var_parts(nlp, n) for n in names}
    times = sorted({p[2] for p in parts.values()})
    rank = {t: i for i, t in enumerate(times)}
    memo: dict[int, Any] = {}
    cons = []
    for c in nlp.induced_constraints(names):
        args = tuple((parts[u][0], parts[u][1], rank[parts[u][2]]) for u in c.variables)
        cons.append((signature(c, memo), args))
    cons.sort(key=repr)
    variables = tuple(sorted((k, e, rank[t]) for k, e, t in parts.values()))
    return Pattern(tuple(cons), variables, len(times), source)


def _intern(table: dict[tuple, int], key: tuple) -> int:
    """The id of ``key`` in key table ``table`` (the next free id for a new key)."""
    return table.setdefault(key, len(table))


class PrefixIndex:
    """The constraints of a growing prefix, keyed for matching: ``(sig, ((kind, entity), ...))`` ->
    list of keyframe tuples; :meth:`add_entries` adds the constraints whose newest keyframe is ``t``.

    ``keys``: a key table (a :class:`ConflictDB`'s ``keys``): keys are stored as their ids there,
    and entries given as ids already are kept as they are (:meth:`ConflictDB.new_index`)."""

    def __init__(self, keys: dict[tuple, int] | None = None) -> None:
        self.keys = keys
        self.index: dict[Any, list[tuple[int, ...]]] = {}
        self.n_keyframes = 0
        self._added: list[list[Any]] = []  # per keyframe, the keys added (to pop it again)

    @staticmethod
    def keyframe_entries(nlp: FactoredNLP, keyframes: Iterable[int] | None = None,
                         memo: dict[int, Any] | None = None) -> dict[int, list[tuple]]:
        """Per keyframe ``t`` (all, or those asked), the ``(key, keyframe tuple)`` entries of the
        constraints of ``nlp`` whose newest keyframe is ``t`` (one pass over the constraints).
        ``memo``: canonical forms of parameter arrays by identity, kept across calls (it holds each
        array, so an id is never reused while it is in the memo)."""
        want = None if keyframes is None else set(keyframes)
        out: dict[int, list[tuple]] = {t: [] for t in (range(nlp.n_keyframes) if want is None else sorted(want))}
        memo = {} if memo is None else memo
        for c in nlp.constraints:
            ps = [_var_parts(nlp, u) for u in c.variables]
            t = max(p[2] for p in ps)
            if want is not None and t not in want:
                continue
            key = (signature(c, memo), tuple((p[0], p[1]) for p in ps))
            out[t].append((key, tuple(p[2] for p in ps)))
        return out

    def add_entries(self, t: int, entries: list[tuple]) -> None:
        """Add keyframe ``t`` (must be ``n_keyframes``) from its :meth:`keyframe_entries`."""
        if t != self.n_keyframes:
            raise ValueError(f"keyframe {t} added out of order (have {self.n_keyframes})")
        added = []
        keys = self.keys
        for key, times in entries:
            if keys is not None and not isinstance(key, int):
                key = _intern(keys, key)
            self.index.setdefault(key, []).append(times)
            added.append(key)
        self._added.append(added)
        self.n_keyframes += 1

    def add_nlp_keyframe(self, nlp: FactoredNLP, t: int) -> None:
        """Add the constraints of ``nlp`` whose newest keyframe is ``t`` (must be ``n_keyframes``)."""
        if t != self.n_keyframes:
            raise ValueError(f"keyframe {t} added out of order (have {self.n_keyframes})")
        self.add_entries(t, self.keyframe_entries(nlp, [t])[t])

    def newest_keys(self) -> list:
        """The keys of the constraints whose newest keyframe is the newest keyframe."""
        return self._added[-1] if self._added else []

    def pop_keyframe(self) -> None:
        for key in self._added.pop():
            lst = self.index[key]
            lst.pop()
            if not lst:
                del self.index[key]
        self.n_keyframes -= 1

    def truncate(self, n_keyframes: int) -> None:
        while self.n_keyframes > n_keyframes:
            self.pop_keyframe()

    @classmethod
    def of(cls, nlp: FactoredNLP) -> "PrefixIndex":
        idx = cls()
        for t, entries in cls.keyframe_entries(nlp).items():
            idx.add_entries(t, entries)
        return idx


@dataclass(frozen=True)
class _Compiled:
    """A stored pattern in matching form: ``cons`` = ``(key, labels)`` per constraint (keys as the
    index stores them), ``on_last`` = whether each touches the last label, ``anchor`` = the key of
    one constraint on the last label (None: no constraint touches it)."""

    pattern: Pattern
    cons: tuple[tuple[Any, tuple[int, ...]], ...]
    on_last: tuple[bool, ...]
    anchor: Any

    @classmethod
    def of(cls, pattern: Pattern, key=lambda k: k) -> "_Compiled":
        last = pattern.n_labels - 1
        cons = tuple((key((sig, tuple((k, e) for k, e, _ in args))), tuple(a[2] for a in args))
                     for sig, args in pattern.constraints)
        on_last = tuple(last in labels for _, labels in cons)
        anchor = next((k for (k, _), o in zip(cons, on_last) if o), None)
        return cls(pattern, cons, on_last, anchor)


def _match(pattern: "Pattern | _Compiled", index: PrefixIndex, last: int) -> dict[int, int] | None:
    """An order-preserving label -> keyframe map sending the pattern into ``index`` with the last
    label on keyframe ``last``, or None (a :class:`Pattern` is matched against raw keys)."""
    comp = pattern if isinstance(pattern, _Compiled) else _Compiled.of(pattern)
    L = comp.pattern.n_labels
    cons = comp.cons
    occ = []
    get = index.index.get
    for k, _ in cons:
        o = get(k)
        if not o:
            return None
        occ.append(o)
    # constraints touching the last label first, then by scarcity of their key
    order = sorted(range(len(cons)), key=lambda i: (not comp.on_last[i], len(occ[i])))
    assign: dict[int, int] = {L - 1: last}

    def consistent(lab: int, t: int) -> bool:
        for l2, t2 in assign.items():
            if (l2 < lab) != (t2 < t) or (l2 == lab) != (t2 == t):
                return False
        return True

    def rec(i: int) -> bool:
        if i == len(order):
            return True
        j = order[i]
        labels = cons[j][1]
        for ts in occ[j]:
            new: list[int] = []
            ok = True
            for lab, t in zip(labels, ts):
                if lab in assign:
                    if assign[lab] != t:
                        ok = False
                        break
                elif consistent(lab, t):
                    assign[lab] = t
                    new.append(lab)
                else:
                    ok = False
                    break
            if ok and rec(i + 1):
                return True
            for lab in new:
                del assign[lab]
        return False

    if not rec(0):
        return None
    # labels of variables in no constraint: any free keyframes in order (there are enough if the
    # labels are spread; the map must stay injective and order-preserving)
    free = [lab for lab in range(L) if lab not in assign]
    for lab in free:
        lo = max([t for l2, t in assign.items() if l2 < lab], default=-1)
        hi = min([t for l2, t in assign.items() if l2 > lab], default=index.n_keyframes)
        if hi - lo < 2:
            return None
        assign[lab] = lo + 1
    return dict(assign)


class ConflictDB:
    """Stored conflict patterns (deduplicated), with matching against prefix indices made by
    :meth:`new_index` (module docstring: keys interned, patterns filed by anchor key)."""

    def __init__(self) -> None:
        self.patterns: list[Pattern] = []
        self.keys: dict[tuple, int] = {}
        self._compiled: list[_Compiled] = []
        self._by_anchor: dict[int, list[int]] = {}
        self._unanchored: list[int] = []
        self._seen: set[tuple] = set()
        self.match_calls = 0

    def __len__(self) -> int:
        return len(self.patterns)

    def intern(self, key: tuple) -> int:
        """The id of ``key`` in this database's key table (a new id for a new key)."""
        return _intern(self.keys, key)

    def new_index(self) -> PrefixIndex:
        """An empty :class:`PrefixIndex` over this database's key table."""
        return PrefixIndex(self.keys)

    def add(self, pattern: Pattern) -> bool:
        """Store ``pattern``; False if an equal one is stored already."""
        key = (pattern.constraints, pattern.variables, pattern.n_labels)
        if key in self._seen:
            return False
        self._seen.add(key)
        i = len(self.patterns)
        self.patterns.append(pattern)
        comp = _Compiled.of(pattern, self.intern)
        self._compiled.append(comp)
        if comp.anchor is None:
            self._unanchored.append(i)
        else:
            self._by_anchor.setdefault(comp.anchor, []).append(i)
        return True

    def first_match(self, index: PrefixIndex, since: int = 0) -> Pattern | None:
        """A stored pattern (the first stored, of those stored at position ``since`` or later)
        contained in ``index`` by a map whose last label is the newest keyframe."""
        if index.keys is not self.keys:
            raise ValueError("first_match needs an index made by this database's new_index()")
        last = index.n_keyframes - 1
        if last < 0:
            return None
        cand = set(self._unanchored)
        by = self._by_anchor
        for k in set(index.newest_keys()):
            hit = by.get(k)
            if hit:
                cand.update(hit)
        for i in sorted(cand):
            if i < since:
                continue
            comp = self._compiled[i]
            if comp.pattern.n_labels > index.n_keyframes:
                continue
            self.match_calls += 1
            if _match(comp, index, last) is not None:
                return comp.pattern
        return None

    def shortest_prefix(self, nlp: FactoredNLP, pattern: Pattern) -> int | None:
        """The fewest actions ``k`` whose prefix of ``nlp`` contains ``pattern`` (None: nowhere)."""
        idx = PrefixIndex()
        comp = _Compiled.of(pattern)
        for t, entries in PrefixIndex.keyframe_entries(nlp).items():
            idx.add_entries(t, entries)
            if pattern.n_labels <= idx.n_keyframes and _match(comp, idx, t) is not None:
                return t
        return None

    def contains(self, nlp: FactoredNLP) -> Pattern | None:
        """A stored pattern contained anywhere in ``nlp``."""
        idx = self.new_index()
        for t, entries in PrefixIndex.keyframe_entries(nlp).items():
            idx.add_entries(t, entries)
            hit = self.first_match(idx)
            if hit is not None:
                return hit
        return None

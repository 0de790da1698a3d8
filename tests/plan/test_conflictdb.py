"""The conflict database: prefix NLPs are sub-NLPs, patterns match shifted keyframes, and only sound matches."""

from pathlib import Path

import pytest

from fnlp_bench.core import parse_actions
from fnlp_bench.nlp import build_nlp
from fnlp_bench.plan.conflictdb import ConflictDB, PrefixIndex, pattern_of, signature
from fnlp_bench.plan.crafted import crafted_problem


def test_prefix_constraints_are_those_of_every_extension():
    scene = crafted_problem("handover")[0]
    full = parse_actions("pick r0 b0\nplace r0 b0 table\npick r1 b0\nplace r1 b0 pad1", scene)
    big = build_nlp(scene, full, x0=False)
    for k in range(len(full) + 1):
        small = build_nlp(scene, full[:k], x0=False)
        key = lambda c: (c.variables, repr(signature(c)))  # noqa: E731
        want = sorted(key(c) for c in big.constraints
                      if max(big.variable(u).t for u in c.variables) <= k)
        assert sorted(key(c) for c in small.constraints) == want


def test_pattern_matches_at_another_keyframe_only_with_the_same_meaning():
    scene = crafted_problem("handover")[0]
    a = build_nlp(scene, parse_actions("pick r1 b0\nplace r1 b0 pad1", scene), x0=False)
    pat = pattern_of(a, ["a[b0,0]", "q[r1,1]", "a[b0,1]"])  # r1 picks b0 from its start
    db = ConflictDB()
    assert db.add(pat) and not db.add(pattern_of(a, ["a[b0,1]", "a[b0,0]", "q[r1,1]"]))
    later = build_nlp(scene, parse_actions("pick r0 b0\nplace r0 b0 pad0\npick r1 b0", scene), x0=False)
    # b0 no longer at its start when r1 picks it at keyframe 3: different Ref, no match
    assert db.contains(later) is None
    shifted = build_nlp(scene, parse_actions("pick r1 b0\nhandover r1 r0 b0\nplace r0 b0 pad1", scene), x0=False)
    assert db.contains(shifted) is pat and db.shortest_prefix(shifted, pat) == 1
    other_robot = build_nlp(scene, parse_actions("pick r0 b0\nplace r0 b0 pad1", scene), x0=False)
    assert db.contains(other_robot) is None


def test_prefix_index_pops_back_to_the_same_state():
    scene = crafted_problem("handover")[0]
    nlp = build_nlp(scene, parse_actions("pick r0 b0\nplace r0 b0 table", scene), x0=False)
    idx = PrefixIndex()
    idx.add_nlp_keyframe(nlp, 0)
    snap = {k: list(v) for k, v in idx.index.items()}
    idx.add_nlp_keyframe(nlp, 1)
    idx.add_nlp_keyframe(nlp, 2)
    idx.truncate(1)
    assert idx.index == snap and idx.n_keyframes == 1


def test_tail_of_a_prefix_nlp_has_the_full_nlps_keyframe_entries():
    """build_nlp(..., from_keyframe=k) keeps exactly the constraints of keyframes >= k (the pruner's tail)."""
    import itertools

    from fnlp_bench.core.goals import parse_goal
    from fnlp_bench.core.scene import Scene
    from fnlp_bench.plan.conflictdb import PrefixIndex
    from fnlp_bench.plan.problems import load_problems
    from fnlp_bench.plan.search import CandidateSearch

    root = Path(__file__).resolve().parents[2] / "datasets" / "problems"
    n = 0
    for p in load_problems("tamp-mini-v1", root):
        scene = Scene.from_json(p["scene_json"])
        for c in itertools.islice(CandidateSearch(scene, parse_goal(p["goal"], scene), 7).candidates(), 3):
            full = build_nlp(scene, c, x0=False)
            for k in range(len(c) + 1):
                tail = build_nlp(scene, c, x0=False, from_keyframe=k)
                assert PrefixIndex.keyframe_entries(tail, range(k, len(c) + 1)) == \
                    PrefixIndex.keyframe_entries(full, range(k, len(c) + 1))
                assert {(x.type, x.variables) for x in tail.constraints} == \
                    {(x.type, x.variables) for x in full.constraints if max(full.variable(u).t for u in x.variables) >= k}
                n += 1
    assert n >= 30
    with pytest.raises(ValueError, match="x0=False"):
        build_nlp(scene, c, from_keyframe=1)


def test_indexed_first_match_equals_trying_every_pattern():
    """Interned keys, anchor filing and ``since`` change no answer: on every keyframe of every
    prefix of the crafted problems' NLPs, ``first_match`` finds a pattern iff brute force (each
    stored pattern matched against raw keys) does, and the first such one."""
    from fnlp_bench.plan.conflictdb import _match

    checked = hits = 0
    for name, text in (("handover", "pick r0 b0\nplace r0 b0 table\npick r1 b0\nplace r1 b0 pad1\npick r1 b0"),
                       ("obstacle", None), ("unreachable", None)):
        from fnlp_bench.core.goals import parse_goal
        from fnlp_bench.plan.search import CandidateSearch

        scene, goal, _ = crafted_problem(name)
        seqs = [parse_actions(text, scene)] if text else []
        for cand in CandidateSearch(scene, parse_goal(goal, scene), 4).candidates():
            seqs.append(cand)
            if len(seqs) > 6:
                break
        nlps = [build_nlp(scene, s, x0=False) for s in seqs]
        db = ConflictDB()
        for nlp in nlps[:3]:  # patterns: small windows of the first NLPs
            names = nlp.variable_names
            for i in range(0, len(names) - 3, max(1, len(names) // 6)):
                db.add(pattern_of(nlp, names[i:i + 3]))
        assert len(db) > 3
        for nlp in nlps:
            idx, raw = db.new_index(), PrefixIndex()
            for t, entries in PrefixIndex.keyframe_entries(nlp).items():
                idx.add_entries(t, entries)
                raw.add_entries(t, entries)
                want = next((p for p in db.patterns if p.n_labels <= raw.n_keyframes and _match(p, raw, t)), None)
                assert db.first_match(idx) is want
                for since in (1, len(db) // 2):
                    later = next((p for p in db.patterns[since:]
                                  if p.n_labels <= raw.n_keyframes and _match(p, raw, t)), None)
                    assert db.first_match(idx, since=since) is later
                checked += 1
                hits += want is not None
    assert checked > 20 and hits > 3
    with pytest.raises(ValueError, match="new_index"):
        ConflictDB().first_match(PrefixIndex())

"""The composition rule of random sequences: the expected share of handover moves, the weight that
matches +Actions to Train, and the byte-level stability of the presets made before the weight."""

import numpy as np
import pytest

from fnlp_bench.errors import UserError
from fnlp_bench.data.presets import get_preset
from fnlp_bench.core.sampling import random_scene
from fnlp_bench.core.sampling import handover_move_share, matched_handover_weight, random_sequence


def _moves(actions) -> tuple[int, int]:
    """(handover moves, moves) of a sequence: every move starts with a pick."""
    return sum(a.kind == "handover" for a in actions), sum(a.kind == "pick" for a in actions)


def _empirical_share(lengths, weight, n, seed) -> float:
    rng = np.random.default_rng(seed)
    hand = moves = 0
    for _ in range(n):
        scene = random_scene(rng, n_robots=2, n_blocks=3, n_obstacles=2)
        L = int(rng.integers(lengths[0], lengths[1] + 1))
        acts = random_sequence(scene, L, rng, handover_weight=weight)
        assert len(acts) == L
        h, m = _moves(acts)
        hand, moves = hand + h, moves + m
    return hand / moves


def test_handover_share_by_hand():
    # lengths 4..7, uniform compositions, lone pick with probability 1/2 at odd lengths:
    # handovers 0, 1/2, 1, 1/2 and moves 2, 5/2, 5/2, 7/2 -> (2) / (10.5) = 4/21
    assert handover_move_share((4, 7)) == pytest.approx(4 / 21)
    # 8..10: handovers 1, 1, 1 and moves 7/2, 17/4, 9/2 -> 3 / 12.25
    assert handover_move_share((8, 10)) == pytest.approx(3 / 12.25)
    with pytest.raises(UserError, match="handover_weight"):
        handover_move_share((4, 7), 0.0)


def test_matched_weight_equalises_the_share():
    w = matched_handover_weight((8, 10), (4, 7))
    assert 0.77 < w < 0.79
    assert handover_move_share((8, 10), w) == pytest.approx(handover_move_share((4, 7)), abs=1e-6)
    assert matched_handover_weight((4, 7), (4, 7)) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("lengths, weight", [((4, 7), 1.0), ((8, 10), 1.0), ((8, 10), 0.779995)])
def test_sampled_sequences_have_the_predicted_share(lengths, weight):
    """An independent check of the formula: the share over 1500 generated sequences (standard
    error about 0.006) is within 0.025 of it."""
    got = _empirical_share(lengths, weight, 1500, seed=7)
    assert got == pytest.approx(handover_move_share(lengths, weight), abs=0.025)


def test_matched_presets_change_only_the_actions_split():
    for old, new in (("quick-v4", "quick-v5"), ("paper-v1", "paper-v2")):
        a, b = get_preset(old), get_preset(new)
        for split in ("train", "blocks", "robots"):
            assert a.to_dict()["splits"][split] == b.to_dict()["splits"][split]
        assert "handover_weight" not in a.to_dict()["splits"]["actions"]
        assert b.splits["actions"].handover_weight == pytest.approx(0.779995)
    assert get_preset("quick").name == "quick-v7" and get_preset("paper").name == "paper-v4"


def test_v6_presets_add_a_test_split_and_grasp_modes_only():
    """quick-v6 / paper-v3 are quick-v5 / paper-v2 with a held-out ``test`` split (Train's spec),
    test splits resized and the grasp-mode mix; nothing else in the splits' recipes moves."""
    for old, new in (("quick-v5", "quick-v6"), ("paper-v2", "paper-v3")):
        a, b = get_preset(old).to_dict()["splits"], get_preset(new).to_dict()["splits"]
        assert set(b) == set(a) | {"test"}
        assert {k: v for k, v in b["test"].items() if k != "n"} == {k: v for k, v in b["train"].items() if k != "n"}
        for split in a:
            strip = lambda d: {k: v for k, v in d.items() if k not in ("n", "grasp_modes")}  # noqa: E731
            assert strip(a[split]) == strip(b[split])
            assert "grasp_modes" not in a[split] and b[split]["grasp_modes"]


def test_v7_presets_change_only_the_labelling_checks():
    """quick-v7 / paper-v4 are quick-v6 / paper-v3 with one restart per enumeration question and
    every MIS rechecked: the same splits (so the same scenes and sequences, NLP for NLP); presets
    made before the fields leave them out of their config, so their datasets' config.json still
    match on resume."""
    for old, new in (("quick-v6", "quick-v7"), ("paper-v3", "paper-v4")):
        a, b = get_preset(old).to_dict(), get_preset(new).to_dict()
        assert "search_restarts" not in a and b.pop("search_restarts") == 1
        assert "recheck_larger_than" not in a and b.pop("recheck_larger_than") == 0
        assert {k: v for k, v in a.items() if k not in ("name", "note")} == \
            {k: v for k, v in b.items() if k not in ("name", "note")}


def test_quick_v8_doubles_only_the_train_split():
    """quick-v8 is quick-v7 with 960 Train NLPs: every other field and split is the same, so its
    test splits and its first 480 Train NLPs are quick-v7's (the seeds depend on split and index)."""
    a, b = get_preset("quick-v7").to_dict(), get_preset("quick-v8").to_dict()
    assert (a["splits"]["train"].pop("n"), b["splits"]["train"].pop("n")) == (480, 960)
    assert {k: v for k, v in a.items() if k not in ("name", "note")} == \
        {k: v for k, v in b.items() if k not in ("name", "note")}


#: random_sequence(scene, L, rng) for L = 5, 6, 8, 9 on random_scene(default_rng(5)), computed with
#: the code before the composition weight existed (git 2e60962)
_PINNED = [
    ['pick r1 b2', 'place r1 b2 table', 'pick r1 b1', 'handover r1 r0 b1', 'place r0 b1 b2'],
    ['pick r0 o1', 'place r0 o1 table', 'pick r1 b2', 'place r1 b2 b1', 'pick r1 b0', 'place r1 b0 b2'],
    ['pick r1 o0', 'place r1 o0 b2', 'pick r1 b0', 'place r1 b0 o0', 'pick r1 b1', 'place r1 b1 b0',
     'pick r1 b1', 'place r1 b1 pad0'],
    ['pick r0 o1', 'place r0 o1 pad1', 'pick r1 b1', 'place r1 b1 b2', 'pick r1 b0', 'place r1 b0 b1',
     'pick r1 b0', 'place r1 b0 table', 'pick r1 b1'],
]


def test_uniform_weight_keeps_the_old_draws():
    """Weight 1 takes the old code path (the same rng draws), so the presets made before the weight
    existed keep their sequences; a weight < 1 draws differently."""
    rng = np.random.default_rng(5)
    scene = random_scene(rng, n_robots=2, n_blocks=3, n_obstacles=2)
    state = rng.bit_generator.state
    got = [[str(a) for a in random_sequence(scene, L, rng, handover_weight=1.0)] for L in (5, 6, 8, 9)]
    assert got == _PINNED
    rng.bit_generator.state = state
    other = [[str(a) for a in random_sequence(scene, L, rng, handover_weight=0.78)] for L in (5, 6, 8, 9)]
    assert other != _PINNED


def test_grasp_mode_mix_changes_only_the_grasps():
    """``grasp_modes=None`` is today's draw; a mix draws the modes after the sequence, so the
    scene and the sequence stay the same and only picks / handovers get a mode from the mix."""
    from dataclasses import replace

    from fnlp_bench.core.sampling import instance
    from fnlp_bench.errors import UserError

    mix = {"pick": {"top": 1, "flip": 1}, "handover": {"side": 1, "side-flip": 1}}
    seen = set()
    for seed in range(30):
        s0, a0 = instance(seed)
        s1, a1 = instance(seed, grasp_modes=None)
        assert s0 == s1 and a0 == a1 and all(a.grasp == "top" for a in a0)
        s2, a2 = instance(seed, grasp_modes=mix)
        assert s2 == s0 and [replace(a, grasp="top") for a in a2] == a0
        for a in a2:
            assert a.grasp in ({"top"} if a.kind == "place" else set(mix[a.kind]))
            seen.add(a.grasp)
    assert seen == {"top", "flip", "side", "side-flip"}
    with pytest.raises(UserError, match="unknown grasp mode 'up'"):
        instance(0, grasp_modes={"up": 1.0})

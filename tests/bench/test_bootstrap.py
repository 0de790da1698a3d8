"""Table I's bootstrap interval (fnlp_bench.bench.evaluator.bootstrap_interval) and how the
leaderboard carries it: coverage where the truth is known, pooling over seeds, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from fnlp_bench.bench.evaluator import bootstrap_interval
from fnlp_bench.bench.leaderboard import aggregate, split_title, table_splits


def _split(rng, p, n_nlps=60):
    """Per-NLP (correct, total) with each variable correct with probability p (the truth)."""
    total = rng.integers(1, 15, size=n_nlps)
    return rng.binomial(total, p), total


def test_coverage_where_the_truth_is_known():
    rng = np.random.default_rng(1)
    p, hits, n_exp = 0.8, 0, 300
    for _ in range(n_exp):
        c, t = _split(rng, p)
        lo, hi = bootstrap_interval(c, t, n_resamples=1000)
        hits += lo <= p <= hi
    assert 0.90 <= hits / n_exp <= 0.99  # nominal 0.95; binomial sd over 300 experiments is 0.013


def test_pooled_over_seeds_covers_the_mean_of_the_seeds_truths():
    rng = np.random.default_rng(2)
    ps, hits, n_exp = np.array([0.7, 0.8, 0.9]), 0, 200
    for _ in range(n_exp):
        total = rng.integers(1, 15, size=60)  # the same NLPs for every seed
        correct = np.stack([rng.binomial(total, p) for p in ps])
        lo, hi = bootstrap_interval(correct, np.stack([total] * 3), n_resamples=1000)
        hits += lo <= ps.mean() <= hi
    assert 0.88 <= hits / n_exp <= 1.0


def test_interval_is_deterministic_and_brackets_the_estimate():
    rng = np.random.default_rng(3)
    c, t = _split(rng, 0.6)
    a, b = bootstrap_interval(c, t), bootstrap_interval(c, t)
    assert a == b and a[0] < c.sum() / t.sum() < a[1]
    assert bootstrap_interval(c, t, seed=1) != a  # the RNG seed is what fixes it
    assert bootstrap_interval([], []) is None and bootstrap_interval([0, 0], [0, 0]) is None
    with pytest.raises(ValueError, match="shape"):
        bootstrap_interval([1, 2], [3])
    # a single NLP: every resample is that NLP
    assert bootstrap_interval([3], [4]) == (0.75, 0.75)


def _record(seed, correct, total, ids, split="test"):
    acc = sum(correct) / sum(total)
    per = {"nlp_id": ids, "n_feasible": total, "correct_feasible": correct,
           "n_infeasible": total, "correct_infeasible": correct}
    return {"model": "gnn", "seed": seed, "dataset": {"sha256": "s" * 64, "preset": "x-v1"},
            "splits": {split: {"table1": {"acc_feasible": acc, "acc_infeasible": acc}, "table2": {},
                               "per_nlp": per}}}


def test_aggregate_carries_the_pooled_interval():
    ids = ["a", "b", "c", "d"]
    r0, r1 = _record(0, [1, 2, 3, 4], [2, 2, 4, 4], ids), _record(1, [2, 2, 3, 3], [2, 2, 4, 4], ids)
    rows = {(r["split"], r["metric"]): r for r in aggregate([r0, r1])}
    row = rows[("test", "acc_infeasible")]
    assert row["ci"] == list(bootstrap_interval([[1, 2, 3, 4], [2, 2, 3, 3]], [[2, 2, 4, 4]] * 2))
    # seeds scored on different NLPs, or a record without counts: no interval
    other = _record(1, [2, 2, 3, 3], [2, 2, 4, 4], ["a", "b", "c", "e"])
    assert {r["ci"] is None for r in aggregate([r0, other]) if r["table"] == "table1"} == {True}
    bare = _record(1, [1], [2], ["a"])
    del bare["splits"]["test"]["per_nlp"]
    assert aggregate([bare])[0]["ci"] is None


def test_the_train_column_is_the_held_out_test_split():
    assert table_splits(["train", "blocks", "test", "val", "actions"]) == ["test", "blocks", "actions"]
    assert table_splits(["actions", "train", "val"]) == ["train", "actions"]
    assert split_title("test", ["test", "train"]) == "Train"
    assert split_title("train", ["train", "blocks"]) == "Train (fit data)"

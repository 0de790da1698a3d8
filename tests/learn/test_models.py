"""Tests for the models: GNN message passing (eq. 4, fnlp_bench.learn.gnn), MLP / MLP-SEQ inputs and shapes
(fnlp_bench.learn.encodings, fnlp_bench.learn.mlp), build_model (fnlp_bench.learn.registry)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from fnlp_bench.core.sampling import random_scene, random_sequence
from fnlp_bench.core.scene import Scene
from fnlp_bench.data import dataset_statistics, nlp_fields, write_hdf5_cache, write_manifest, write_shard
from fnlp_bench.errors import UserError
from fnlp_bench.learn import (
    ACTION_DIM, EDGE_ARITY, ENTITY_DIM, GNN, MLP, SCENE_DIM, VERBS, Z_TILDE_DIM, FNLPDataset, MLPData, MLPSeq,
    build_model, collate_graphs, mlp_inputs,
)
from fnlp_bench.nlp import FEATURE_DIM, build_nlp


# ----------------------------------------------------------------------------------------------
# Synthetic records: real scenes, sequences and Factored-NLPs, labels from a simple reach rule
# ----------------------------------------------------------------------------------------------
def synthetic_record(split: str, index: int, seed: int = 0, length: int = 4, reach: float = 0.62) -> dict:
    """A schema-valid record of a real NLP (no solving): the variables of a ``pick`` Kin constraint
    whose object starts farther than ``reach`` from the acting robot's base form an MIS."""
    rng = np.random.default_rng([seed, index, len(split)])
    scene = random_scene(rng)
    actions = random_sequence(scene, length, rng)
    nlp = build_nlp(scene, actions, x0=False)
    idx = nlp._index
    mis = []
    for c in nlp.constraints:
        if c.type == "Kin" and c.subtype == "pick":
            q = next(v for v in c.variables if v.startswith("q["))
            obj = c.variables[0].split("[")[1].split(",")[0]
            r = scene.robot(q.split("[")[1].split(",")[0])
            x, y, _, _ = scene.object_start_world(obj)
            if math.hypot(x - r.x, y - r.y) > reach:
                m = sorted(idx[v] for v in c.variables)
                if m not in mis:
                    mis.append(m)
    y = np.ones(len(nlp.variables), np.int8)
    for m in mis:
        y[m] = 0
    return {
        "nlp_id": f"{split}-{index:06d}", "split": split, "index": index, "seed": index,
        **nlp_fields(nlp, scene, actions),
        "feasible": not mis, "y": y, "mis": mis,
        "labelling": {"complete": True, "budget_hit": False, "calls_feasible": 0, "calls_infeasible": 0,
                      "cache_hits": 0, "dropped_false_mis": 0, "certified": [True] * len(mis)},
    }


def write_synthetic_dataset(d, n_train: int = 12, n_test: int = 4, val_fraction: float = 0.25,
                            length: int = 4) -> dict:
    """A small dataset directory (shards, ``{split}.h5``, manifest) with splits ``train`` and ``actions``."""
    recs = {"train": [synthetic_record("train", i, length=length) for i in range(n_train)],
            "actions": [synthetic_record("actions", i, length=length + 3) for i in range(n_test)]}
    files = {}
    for s, rs in recs.items():
        half = len(rs) // 2
        for part, k in ((rs[:half], 0), (rs[half:], 1)):
            files |= {f"shards/{f}": h for f, h in write_shard(part, d / "shards", f"{s}-{k:05d}").items()}
        files |= write_hdf5_cache(d / "shards", d / f"{s}.h5", split=s)
    cfg = {"preset": {"name": "synthetic", "val_fraction": val_fraction, "splits": {"train": {"n": n_train}}}}
    write_manifest(d, cfg, files, {s: len(r) for s, r in recs.items()}, dataset_statistics(d))
    return recs


@pytest.fixture(scope="module")
def record():
    return synthetic_record("train", 3, length=5)


# ----------------------------------------------------------------------------------------------
# GNN
# ----------------------------------------------------------------------------------------------
def _random_graph(n: int = 12, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, FEATURE_DIM, generator=g)

    def rows(m, k, pad=False):
        e = torch.stack([torch.randperm(n, generator=g)[:k] for _ in range(m)])
        if pad:
            e[::2, -1] = -1
        return e

    edges = {"Equal": rows(5, 2), "Kin": rows(4, 4, pad=True), "PoseDiff": rows(6, 3, pad=True),
             "Collision": rows(7, 2)}
    return x, edges


def test_gnn_output_shape_and_no_edge_types():
    torch.manual_seed(0)
    m = GNN(hidden=16, rounds=3)
    x, edges = _random_graph()
    assert m(x, edges).shape == (12,)
    assert m(x, {}).shape == (12,)
    assert m(x, {"Kin": torch.zeros(0, 4, dtype=torch.long)}).shape == (12,)


def test_gnn_permutation_equivariance():
    torch.manual_seed(1)
    m = GNN(hidden=16, rounds=3).double()
    x, edges = _random_graph(n=12, seed=2)
    x = x.double()
    perm = torch.randperm(12, generator=torch.Generator().manual_seed(3))
    inv = torch.empty_like(perm)
    inv[perm] = torch.arange(12)  # old index i sits at new position inv[i]
    x2 = x[perm]
    edges2 = {t: torch.where(e >= 0, inv[e.clamp(min=0)], e) for t, e in edges.items()}
    # constraints listed in another order too
    edges2 = {t: e[torch.randperm(e.shape[0], generator=torch.Generator().manual_seed(4))] for t, e in edges2.items()}
    out, out2 = m(x, edges), m(x2, edges2)
    torch.testing.assert_close(out2, out[perm], rtol=1e-10, atol=1e-10)


def test_max_aggregation_matches_loop():
    torch.manual_seed(2)
    m = GNN(hidden=8, rounds=1)
    x, edges = _random_graph(n=10, seed=5)
    edges["Equal"] = edges["Equal"][:2]
    h = torch.randn(10, 8)
    got = m.aggregate(h, edges)
    incoming: dict[int, list[torch.Tensor]] = {}
    for t, e in edges.items():
        k = m.edge_arity[t]
        for row in e.tolist():
            inp = torch.cat([h[v] if v >= 0 else torch.zeros(8) for v in row])
            msg = m.message[t](inp).reshape(k, 8)
            for s, v in enumerate(row):
                if v >= 0:
                    incoming.setdefault(v, []).append(msg[s])
    want = torch.zeros(10, 8)
    for v, ms in incoming.items():
        want[v] = torch.stack(ms).max(0).values
    torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-6)
    isolated = sorted(set(range(10)) - set(incoming))
    if isolated:
        assert torch.all(got[isolated] == 0)
    # a variable with no constraint gets zeros
    assert torch.all(m.aggregate(h, {"Equal": torch.tensor([[0, 1]])})[2:] == 0)


def test_messages_are_typed_and_ordered():
    """0 -Equal- 1 and 0 -Kin- 2 (3 padded slots): with one round, Message_Equal does not reach 2."""
    torch.manual_seed(3)
    m = GNN(hidden=8, rounds=1)
    x = torch.randn(3, FEATURE_DIM)
    edges = {"Equal": torch.tensor([[0, 1]]), "Kin": torch.tensor([[0, 2, -1, -1]])}
    base = m(x, edges).detach()
    with torch.no_grad():
        for p in m.message["Equal"].parameters():
            p.add_(torch.randn_like(p))
    after = m(x, edges).detach()
    assert after[2] == base[2]  # only connected through Kin
    assert after[1] != base[1] and after[0] != base[0]
    # changing variable 1 (Equal-only neighbour of 0) does not reach 2 in one round ...
    x1 = x.clone()
    x1[1] += 1.0
    assert m(x1, edges)[2] == after[2]
    # ... but does in two
    m.rounds = 2
    assert m(x1, edges)[2] != m(x, edges)[2]
    m.rounds = 1
    # the argument order matters (ordered concatenation)
    swapped = m(x, {"Equal": torch.tensor([[0, 1]]), "Kin": torch.tensor([[2, 0, -1, -1]])}).detach()
    assert not torch.allclose(swapped, after)


def test_gnn_padding_equals_narrow_rows_and_rejects_wide_or_unknown():
    torch.manual_seed(4)
    m = GNN(hidden=8, rounds=2)
    x = torch.randn(4, FEATURE_DIM)
    a = m(x, {"Kin": torch.tensor([[0, 1, 2, -1]])})
    b = m(x, {"Kin": torch.tensor([[0, 1, 2]])})
    torch.testing.assert_close(a, b)
    with pytest.raises(ValueError, match="Equal"):
        m(x, {"Equal": torch.tensor([[0, 1, 2]])})
    with pytest.raises(ValueError, match="Bogus"):
        m(x, {"Bogus": torch.tensor([[0, 1]])})


def test_gnn_on_collated_batch_matches_single_graphs(tmp_path):
    recs = [synthetic_record("train", i, length=3) for i in range(3)]
    write_shard(recs, tmp_path, "train-0")
    write_hdf5_cache(tmp_path, tmp_path / "train.h5", split="train")
    ds = FNLPDataset(tmp_path / "train.h5", in_memory=True)
    torch.manual_seed(5)
    m = GNN(hidden=16, rounds=3)
    b = collate_graphs([ds[i] for i in range(3)], arity=EDGE_ARITY)
    out = m(b.x, b.edges)
    for i in range(3):
        g = ds[i]
        torch.testing.assert_close(out[b.ptr[i]:b.ptr[i + 1]], m(g.x, g.edges), rtol=1e-5, atol=1e-5)


# ----------------------------------------------------------------------------------------------
# MLP inputs and baselines
# ----------------------------------------------------------------------------------------------
def test_mlp_inputs_encoding(record):
    inp = mlp_inputs(record)
    n = len(record["y"])
    assert inp["z"].shape == (n, Z_TILDE_DIM) and inp["actions"].shape == (12, ACTION_DIM)
    assert inp["scene"].shape == (SCENE_DIM,) and inp["y"].shape == (n,)
    assert all(a.dtype == np.float32 for a in inp.values())
    np.testing.assert_array_equal(inp["z"][:, :FEATURE_DIM], record["features"])
    np.testing.assert_array_equal(inp["z"][:, FEATURE_DIM], record["variables"]["t"])
    scene = json.loads(record["scene_json"])
    # entity descriptor: robots carry their base pose, objects their start pose and size
    i = record["variables"]["entity"].index("r0")
    r0 = scene["robots"][0]
    np.testing.assert_allclose(inp["z"][i, FEATURE_DIM + 1:], [1, 0, 0, 0, r0["x"], r0["y"], r0["z"], math.cos(r0["yaw"]),
                                                               math.sin(r0["yaw"]), 0, 0, 0], rtol=1e-6)
    sc = Scene.from_json(record["scene_json"])
    j = record["variables"]["entity"].index("b1")
    x, y, z, yaw = sc.object_start_world("b1")
    np.testing.assert_allclose(inp["z"][j, FEATURE_DIM + 1:], [0, 1, 0, 0, x, y, z, math.cos(yaw), math.sin(yaw),
                                                               *sc.object("b1").size], rtol=1e-5, atol=1e-6)
    # action tokens: valid flag, one-hot verb, then zero rows
    L = len(record["actions"])
    assert inp["actions"][:L, 0].tolist() == [1.0] * L and not inp["actions"][L:].any()
    for k, a in enumerate(record["actions"]):
        assert inp["actions"][k, 1 + VERBS.index(a.split()[0])] == 1.0
        assert inp["actions"][k, 1:4].sum() == 1.0
    # scene: 5 objects, then zero padding up to 8, then robots
    C = inp["scene"].reshape(-1, ENTITY_DIM)
    assert C[:5].any(axis=1).all() and not C[5:8].any() and C[8:10].any(axis=1).all() and not C[10].any()


def test_mlp_inputs_rejects_too_long_sequences(record):
    with pytest.raises(ValueError, match="actions"):
        mlp_inputs(record, max_actions=2)


@pytest.mark.parametrize("cls", [MLP, MLPSeq])
def test_mlp_forward_shapes(cls):
    recs = [synthetic_record("train", i, length=3 + i) for i in range(3)]
    data = MLPData(recs)
    b = data.batch([2, 0])
    torch.manual_seed(0)
    m = cls(hidden=32, layers=2)
    out = m(b.z, b.actions, b.scene, b.batch)
    assert out.shape == (len(recs[2]["y"]) + len(recs[0]["y"]),)
    assert b.nlp_ids == [recs[2]["nlp_id"], recs[0]["nlp_id"]]
    assert torch.equal(b.ptr, torch.tensor([0, len(recs[2]["y"]), len(recs[2]["y"]) + len(recs[0]["y"])]))
    # per-variable outputs do not depend on which other NLPs share the batch
    single = data.batch([0])
    torch.testing.assert_close(out[b.ptr[1]:], m(single.z, single.actions, single.scene, single.batch))


def test_mlp_seq_ignores_padding_rows():
    recs = [synthetic_record("train", 0, length=3)]
    b = MLPData(recs).batch([0])
    torch.manual_seed(0)
    m = MLPSeq(hidden=16, layers=2)
    a2 = b.actions.clone()
    a2[:, 5:, 1:] = 7.0  # garbage after the end (valid flag stays 0)
    torch.testing.assert_close(m(b.z, b.actions, b.scene, b.batch), m(b.z, a2, b.scene, b.batch))


def test_build_model():
    assert isinstance(build_model("gnn", {"hidden": 8, "rounds": 2}), GNN)
    assert build_model("gnn", {"hidden": 8, "rounds": 2}).rounds == 2
    assert type(build_model("mlp")) is MLP
    assert isinstance(build_model("MLP_SEQ"), MLPSeq)
    with pytest.raises(UserError, match="did you mean 'gnn'"):
        build_model("gnm")
    with pytest.raises(UserError, match="unknown model"):
        build_model("transformer")

"""The PyTorch Geometric adapter: to_pyg's encoding against the stored records and build_nlp, the
split Dataset, two training steps of a PyG heterogeneous model, and the missing-extra error."""

from __future__ import annotations

import importlib.util
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch

from fnlp_bench.core import Scene, parse_actions
from fnlp_bench.data import generate, iter_records
from fnlp_bench.errors import UserError
from fnlp_bench.learn import PYG_SUBTYPES, FNLPPyGDataset, pyg_metadata, to_pyg
from fnlp_bench.nlp import CONSTRAINT_TYPES, TYPES, build_nlp

needs_pyg = pytest.mark.skipif(importlib.util.find_spec("torch_geometric") is None,
                               reason='needs the pyg extra: pip install -e ".[pyg]"')
SPLITS = ["train", "actions"]  # 6 + 3 NLPs of tiny; one of the actions NLPs is infeasible


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    generate("tiny", SPLITS, d, seed=0, workers=1)
    return d, {s: list(iter_records(d, s)) for s in SPLITS}


def _args(g, ctype: str) -> list[list[int]]:
    """Arguments of each constraint node of ``ctype``, in slot order, read back from the arg{k} relations."""
    out = [[] for _ in range(g[ctype].num_nodes)]
    for k in range(TYPES[ctype].arity):
        src, dst = g["variable", f"arg{k}", ctype].edge_index.tolist()
        assert dst == sorted(dst)
        for s, d in zip(src, dst):
            assert len(out[d]) == k, "slot k of a constraint without slot k-1"
            out[d].append(s)
    return out


@needs_pyg
@pytest.mark.parametrize("unary, reverse", [(True, True), (False, False)])
def test_every_record_round_trips(tiny, unary, reverse):
    _, recs = tiny
    node_types, edge_types = pyg_metadata(unary=unary, reverse=reverse)
    n_records = 0
    for rec in recs["train"] + recs["actions"]:
        g = to_pyg(rec, unary=unary, reverse=reverse)
        n_records += 1
        assert g.metadata() == (node_types, edge_types)
        assert (g.nlp_id, g.split, bool(g.feasible.item())) == (rec["nlp_id"], rec["split"], rec["feasible"])
        v = g["variable"]
        n = len(rec["variables"]["name"])
        assert v.num_nodes == n and v.name == rec["variables"]["name"]
        assert torch.equal(v.x, torch.from_numpy(rec["features"]))
        assert v.y.dtype == torch.float32 and v.y.tolist() == rec["y"].tolist()
        assert v.t.tolist() == rec["variables"]["t"]
        con = rec["constraints"]
        kept = [j for j, a in enumerate(con["variables"]) if unary or len(a) > 1]
        assert sum(g[t].num_nodes for t in node_types[1:]) == len(kept)
        seen = []
        for t in node_types[1:]:
            c = g[t]
            js = c.con_index.tolist()
            seen += js
            assert [con["type"][j] for j in js] == [t] * len(js)
            assert [PYG_SUBTYPES[t][s] for s in c.subtype.tolist()] == [con["subtype"][j] for j in js]
            assert torch.equal(c.x.argmax(1), c.subtype) and c.x.shape == (len(js), len(PYG_SUBTYPES[t]))
            assert _args(g, t) == [con["variables"][j] for j in js]  # argument order kept
            assert c.n_args.tolist() == [len(con["variables"][j]) for j in js]
            for k in range(TYPES[t].arity):
                fwd = g["variable", f"arg{k}", t].edge_index
                assert fwd.shape[1] == sum(len(con["variables"][j]) > k for j in js)
                if reverse:
                    assert torch.equal(g[t, f"rev_arg{k}", "variable"].edge_index, fwd.flip(0))
        assert sorted(seen) == kept
    assert n_records == 9
    assert len(edge_types) == (2 if reverse else 1) * sum(TYPES[t].arity for t in node_types[1:])
    if not unary:
        assert not {"Ref", "Grasp", "Pos"} & set(node_types) and "Collision" in node_types


@needs_pyg
def test_same_graph_as_build_nlp(tiny):
    _, recs = tiny
    rec = next(r for r in recs["actions"] if not r["feasible"])
    nlp = build_nlp(Scene.from_json(rec["scene_json"]), parse_actions("\n".join(rec["actions"])), x0=False)
    g = to_pyg(rec)
    assert g["variable"].name == [v.name for v in nlp.variables]
    assert g["variable"].t.tolist() == [v.t for v in nlp.variables]
    n_con = 0
    for t in CONSTRAINT_TYPES:
        for j, args in zip(g[t].con_index.tolist(), _args(g, t)):
            c = nlp.constraints[j]
            assert c.type == t
            assert [g["variable"].name[i] for i in args] == list(c.variables)
            n_con += 1
    assert n_con == len(nlp.constraints)
    assert g["variable"].y.min() == 0  # the infeasible one has a MIS


@needs_pyg
def test_subtype_vocabulary_and_bad_records(tiny):
    _, recs = tiny
    assert set(PYG_SUBTYPES) == set(CONSTRAINT_TYPES) and all(PYG_SUBTYPES.values())
    rec = recs["train"][0]
    bad = {**rec, "constraints": {**rec["constraints"], "subtype": ["nonsense"] + rec["constraints"]["subtype"][1:]}}
    with pytest.raises(ValueError, match="subtype 'nonsense'"):
        to_pyg(bad)
    with pytest.raises(ValueError, match="features"):
        to_pyg({**rec, "features": rec["features"][:-1]})


@needs_pyg
def test_dataset_over_a_split(tiny):
    d, recs = tiny
    from torch_geometric.data import Dataset

    ds = FNLPPyGDataset(d, "actions")
    assert isinstance(ds, FNLPPyGDataset) and isinstance(ds, Dataset)
    assert len(ds) == 3 and ds.split == "actions" and ds.nlp_ids == [r["nlp_id"] for r in recs["actions"]]
    assert ds[1].nlp_id == recs["actions"][1]["nlp_id"]
    again = pickle.loads(pickle.dumps(ds))
    assert again.nlp_ids == ds.nlp_ids and torch.equal(again[2]["variable"].x, ds[2]["variable"].x)
    with pytest.raises(UserError, match="no split 'robots'; it has actions, train"):
        FNLPPyGDataset(d, "robots")


@needs_pyg
def test_dataset_verifies_the_manifest(tiny, tmp_path):
    d, _ = tiny
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(d), str(copy)], check=True)
    shard = sorted((copy / "shards" / "variables").glob("actions-*.parquet"))[0]
    shard.write_bytes(shard.read_bytes()[:-8] + b"12345678")
    with pytest.raises(UserError, match="sha256 mismatch"):
        FNLPPyGDataset(copy, "actions")


@needs_pyg
def test_two_training_steps_of_a_pyg_model(tiny):
    from torch_geometric.loader import DataLoader
    from torch_geometric.nn import SAGEConv, to_hetero

    class SAGE(torch.nn.Module):  # to_hetero reads the argument names: `edge_index` is edge-level
        def __init__(self):
            super().__init__()
            self.conv1 = SAGEConv((-1, -1), 16)
            self.conv2 = SAGEConv((-1, -1), 1)

        def forward(self, x, edge_index):
            return self.conv2(self.conv1(x, edge_index).relu(), edge_index)

    d, _ = tiny
    torch.manual_seed(0)
    ds = FNLPPyGDataset(d, "train")
    loader = DataLoader(ds, batch_size=3, shuffle=True)
    model = to_hetero(SAGE(), pyg_metadata(), aggr="sum")
    first = next(iter(loader))
    with torch.no_grad():  # materialise the lazy (-1) input sizes
        model(first.x_dict, first.edge_index_dict)
    before = [p.detach().clone() for p in model.parameters()]
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for batch in loader:  # 6 NLPs, batches of 3: two steps
        assert batch.num_graphs == 3
        out = model(batch.x_dict, batch.edge_index_dict)["variable"].squeeze(-1)
        assert out.shape == batch["variable"].y.shape
        loss = torch.nn.functional.binary_cross_entropy_with_logits(out, batch["variable"].y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert len(losses) == 2 and np.isfinite(losses).all()
    changed = [not torch.equal(a, b) for a, b in zip(before, model.parameters())]
    assert sum(changed) > len(changed) / 2, f"{sum(changed)} of {len(changed)} parameter tensors changed"


def test_missing_torch_geometric_says_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch_geometric", None)  # `import torch_geometric` raises ImportError
    monkeypatch.setitem(sys.modules, "torch_geometric.data", None)
    for make in (lambda: to_pyg({}), lambda: FNLPPyGDataset(tmp_path, "train")):
        with pytest.raises(UserError, match=r'pip install -e "\.\[pyg\]"'):
            make()


def test_learn_imports_without_torch_geometric():
    code = ("import sys, fnlp_bench.learn as L\n"
            "assert 'torch_geometric' not in sys.modules\n"
            "sys.modules['torch_geometric'] = None\n"
            "from fnlp_bench.learn import *\n"
            "assert L.pyg_metadata()[0][0] == 'variable'\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr

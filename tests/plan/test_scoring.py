"""The planner's in-memory graph of a candidate NLP is the graph a model reads for the same NLP
stored as a record (Parquet shard -> HDF5 cache -> FNLPDataset), with and without subtype edges."""

import numpy as np
import pytest

from fnlp_bench.core import parse_actions
from fnlp_bench.data import nlp_fields, write_hdf5_cache, write_shard
from fnlp_bench.learn import FNLPDataset
from fnlp_bench.nlp import build_nlp
from fnlp_bench.plan.crafted import crafted_problem
from fnlp_bench.plan.scoring import nlp_graph


def _record(nlp, scene, actions, index):
    """A stored record of ``nlp`` as data.generate.make_record writes it (labels: all feasible)."""
    n = len(nlp.variables)
    return {
        "nlp_id": f"train-{index:06d}", "split": "train", "index": index, "seed": index,
        **nlp_fields(nlp, scene, actions),
        "feasible": True, "y": np.ones(n, dtype=np.int8), "mis": [],
        "labelling": {"complete": True, "budget_hit": False, "calls_feasible": 1, "calls_infeasible": 0,
                      "cache_hits": 0, "dropped_false_mis": 0, "certified": []},
    }


def _rows(e):
    return sorted(tuple(int(v) for v in r if int(v) >= 0) for r in e.tolist())


@pytest.mark.parametrize("by_subtype", [False, True])
def test_candidate_graph_equals_the_stored_graph(tmp_path, by_subtype):
    scene = crafted_problem("obstacle")[0]
    seqs = ["pick r0 o0\nplace r0 o0 table\npick r0 b0\nplace r0 b0 pad0", "pick r0 b0\nplace r0 b0 pad0"]
    built = []
    for i, text in enumerate(seqs):
        acts = parse_actions(text, scene)
        built.append((build_nlp(scene, acts), acts))
    write_shard([_record(nlp, scene, acts, i) for i, (nlp, acts) in enumerate(built)], tmp_path, "train-0")
    write_hdf5_cache(tmp_path, tmp_path / "train.h5", split="train")
    ds = FNLPDataset(tmp_path / "train.h5", by_subtype=by_subtype)
    for i, (nlp, _) in enumerate(built):
        stored, mine = ds[i], nlp_graph(nlp, by_subtype)
        np.testing.assert_array_equal(mine.x.numpy(), stored.x.numpy())
        np.testing.assert_array_equal(mine.t.numpy(), stored.t.numpy())
        np.testing.assert_array_equal(mine.var_class.numpy(), stored.var_class.numpy())
        assert {k for k, e in stored.edges.items() if len(e)} == set(mine.edges)
        for k, e in mine.edges.items():
            assert _rows(e) == _rows(stored.edges[k]), k
    ds.close()

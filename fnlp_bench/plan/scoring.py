"""Per-variable scores of a trained run's GNN on an NLP built in memory (the planner's candidates
are not in any dataset): the NLP as a :class:`~fnlp_bench.learn.Graph`, one forward pass.

The graph is the one the HDF5 cache holds for a stored NLP (``fnlp_bench.data.hdf5``): features
``nlp.features()``, per non-unary constraint type (or ``type/subtype`` for a ``messages="subtype"``
model) the rows of variable indices, ``-1``-padded to the model's ``edge_arity``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from fnlp_bench.errors import UserError
from fnlp_bench.learn import Graph, collate_graphs, edge_key, forward, load_model
from fnlp_bench.nlp import FactoredNLP
from fnlp_bench.nlp.features import VARIABLE_CLASSES

__all__ = ["GNNScorer", "nlp_graph"]


def nlp_graph(nlp: FactoredNLP, by_subtype: bool = False) -> Graph:
    """``nlp`` as the :class:`Graph` a model reads (labels unknown: ``y`` is all ones)."""
    idx = nlp._index
    rows: dict[str, list[list[int]]] = {}
    for c in nlp.constraints:
        if len(c.variables) < 2:
            continue
        k = edge_key(c.type, c.subtype) if by_subtype else c.type
        rows.setdefault(k, []).append([idx[u] for u in c.variables])
    edges = {}
    for k, rs in rows.items():
        w = max(len(r) for r in rs)
        a = np.full((len(rs), w), -1, dtype=np.int64)
        for i, r in enumerate(rs):
            a[i, :len(r)] = r
        edges[k] = torch.from_numpy(a)
    n = len(nlp.variables)
    cls = {c: i for i, c in enumerate(VARIABLE_CLASSES)}
    return Graph(x=torch.from_numpy(np.ascontiguousarray(nlp.features(), dtype=np.float32)),
                 y=torch.ones(n), t=torch.tensor([v.t for v in nlp.variables], dtype=torch.long),
                 var_class=torch.tensor([cls[v.cls] for v in nlp.variables], dtype=torch.long),
                 edges=edges, feasible=False, nlp_id="candidate", index=0)


class GNNScorer:
    """A trained run's model as ``scores(nlp) -> (n_variables,) p_feasible`` (low = likely in a conflict)."""

    def __init__(self, run_dir: Path | str) -> None:
        self.run_dir = Path(run_dir)
        self.model, self.config = load_model(self.run_dir)
        if self.config.model != "gnn":
            raise UserError(f"run {self.run_dir} holds a {self.config.model} model; the planner's gnn methods "
                            f"need a GNN run (fnlp-bench train --model gnn)")
        if self.config.threads:
            torch.set_num_threads(int(self.config.threads))
        self.by_subtype = self.config.messages == "subtype"

    @torch.no_grad()
    def __call__(self, nlp: FactoredNLP) -> np.ndarray:
        g = nlp_graph(nlp, self.by_subtype)
        for k, e in g.edges.items():
            if k not in self.config.edge_arity or e.shape[1] > int(self.config.edge_arity[k]):
                raise UserError(f"constraint type {k} with {e.shape[1]} variables does not fit the model of "
                                f"{self.run_dir} (edge_arity {dict(self.config.edge_arity)}); retrain it")
        b = collate_graphs([g], arity=dict(self.config.edge_arity))
        return torch.sigmoid(forward(self.model, b)).numpy().astype(float)

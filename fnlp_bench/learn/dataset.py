"""The graphs of a split: PyTorch access to the packed HDF5 training cache (:func:`fnlp_bench.data.write_hdf5_cache`).

:class:`FNLPDataset` yields one :class:`Graph` per NLP; :func:`collate_graphs` packs a list of them
into a :class:`GraphBatch` (disjoint union, PyG style: a ``batch`` vector maps each variable to its
graph).  Use ``DataLoader(ds, batch_size=..., collate_fn=collate_graphs)``.  The HDF5 file is
opened lazily in each process, so ``num_workers > 0`` is safe.  A cache inside a dataset folder (one
with a ``manifest.json``) is verified against the manifest first
(:func:`fnlp_bench.data.verify_dataset`: sha256, listed, counts).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from fnlp_bench.data import MANIFEST_NAME, SCHEMA_VERSION, verify_dataset
from fnlp_bench.errors import UserError

__all__ = ["Graph", "GraphBatch", "FNLPDataset", "collate_graphs"]


@dataclass
class Graph:
    """One NLP.  ``edges[type]`` is ``(n_cons, arity)`` long of *local* variable indices, ``-1``-padded."""

    x: torch.Tensor  # (n_vars, FEATURE_DIM) float32
    y: torch.Tensor  # (n_vars,) float32, 1 = in no MIS
    t: torch.Tensor  # (n_vars,) long, keyframe index
    var_class: torch.Tensor  # (n_vars,) long, index into VARIABLE_CLASSES
    edges: dict[str, torch.Tensor]
    feasible: bool
    nlp_id: str
    index: int  # position in the dataset

    @property
    def num_nodes(self) -> int:
        return int(self.x.shape[0])


@dataclass
class GraphBatch:
    """A disjoint union of graphs.  ``edges[type]`` holds *global* variable indices (``-1`` = padding)."""

    x: torch.Tensor  # (total_vars, FEATURE_DIM) float32
    y: torch.Tensor  # (total_vars,) float32
    batch: torch.Tensor  # (total_vars,) long, graph of each variable
    edges: dict[str, torch.Tensor]
    t: torch.Tensor  # (total_vars,) long
    var_class: torch.Tensor  # (total_vars,) long
    ptr: torch.Tensor  # (n_graphs + 1,) long, variable offsets of the graphs
    feasible: torch.Tensor  # (n_graphs,) float32, 1 = feasible NLP
    n_graphs: int
    nlp_ids: list[str] = field(default_factory=list)
    sub: list | None = None
    """Per graph, its :class:`~fnlp_bench.learn.sub_nlp.SubNLPInfo` (or ``None``) where the source attached it (training with
    the ``sub-nlp`` augmentation); :func:`~fnlp_bench.learn.sub_nlp.restrict_sub_nlps` consumes it, and batches that gain
    variables (:func:`~fnlp_bench.learn.augment.add_idle_robots`) or move to a device do not carry it."""

    def to(self, device, non_blocking: bool = False) -> "GraphBatch":
        mv = lambda a: a.to(device, non_blocking=non_blocking)  # noqa: E731
        return GraphBatch(mv(self.x), mv(self.y), mv(self.batch), {k: mv(v) for k, v in self.edges.items()},
                          mv(self.t), mv(self.var_class), mv(self.ptr), mv(self.feasible), self.n_graphs,
                          list(self.nlp_ids))

    def pin_memory(self) -> "GraphBatch":
        pm = lambda a: a.pin_memory()  # noqa: E731
        return GraphBatch(pm(self.x), pm(self.y), pm(self.batch), {k: pm(v) for k, v in self.edges.items()},
                          pm(self.t), pm(self.var_class), pm(self.ptr), pm(self.feasible), self.n_graphs,
                          list(self.nlp_ids))


_NODE_ARRAYS = ("features", "y", "var_t", "var_kind_class")


class FNLPDataset(Dataset):
    """Per-NLP graphs from one HDF5 cache file.

    ``in_memory=True`` loads every array once (fast for small caches); otherwise each item reads
    its slices from the file, which is opened lazily in each worker process.  ``by_subtype=True``
    keys each graph's edges by ``type/subtype`` (``Kin/pick``; a type without subtypes keeps its
    name), for a GNN with one Message network per subtype.
    """

    def __init__(self, path: Path | str, in_memory: bool = False, by_subtype: bool = False) -> None:
        self.path = Path(path)
        self.in_memory = in_memory
        self.by_subtype = by_subtype
        if not self.path.is_file():
            raise UserError(f"HDF5 cache {self.path} not found; write it with fnlp-bench generate")
        if (self.path.parent / MANIFEST_NAME).exists():  # a dataset folder's cache: verified like every reader
            if self.path.name not in verify_dataset(self.path.parent):
                raise UserError(f"file {self.path} is not listed in {self.path.parent / MANIFEST_NAME}; it is not "
                                f"part of the dataset: delete it, or rerun fnlp-bench generate into a fresh --out")
        try:
            with h5py.File(self.path, "r") as f:
                v = f.attrs.get("schema_version")
                if v is None or int(v) != SCHEMA_VERSION:
                    raise UserError(f"file {self.path} has schema version {None if v is None else int(v)}, this "
                                    f"fnlp-bench reads version {SCHEMA_VERSION}; regenerate with fnlp-bench generate")
                self.edge_types: list[str] = json.loads(f.attrs["edge_types"])
                self.edge_arity: dict[str, int] = {t: int(f["edges"][t].attrs["arity"]) for t in self.edge_types}
                self.edge_subtypes: dict[str, list[str]] = {
                    t: json.loads(f["edges"][t].attrs["subtypes"]) for t in self.edge_types}
                self.variable_classes: list[str] = json.loads(f.attrs["variable_classes"])
                self.feature_dim = int(f.attrs["feature_dim"])
                self._var_offsets = f["var_offsets"][()]
                self._edge_offsets = {t: f["edges"][t]["offsets"][()] for t in self.edge_types}
                self.nlp_ids: list[str] = [s.decode() if isinstance(s, bytes) else s for s in f["nlp_ids"][()]]
                self.feasible = f["nlp_feasible"][()].astype(bool)
                self._mem = None
                if in_memory:
                    self._mem = {k: f[k][()] for k in _NODE_ARRAYS}
                    self._mem.update({f"edges/{t}": f["edges"][t]["index"][()] for t in self.edge_types})
                    if by_subtype:
                        self._mem.update({f"edges/{t}/subtype": f["edges"][t]["subtype"][()]
                                          for t in self.edge_types})
        except UserError:
            raise
        except Exception as e:  # noqa: BLE001
            raise UserError(f"file {self.path} is not a readable fnlp-bench HDF5 cache ({str(e).splitlines()[0]}); "
                            f"delete it and rerun fnlp-bench generate to rewrite it") from None
        self._h5 = None
        self._pid = None

    def __len__(self) -> int:
        return len(self.nlp_ids)

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_h5"] = None
        state["_pid"] = None
        return state

    def _file(self):
        if self._h5 is None or self._pid != os.getpid():
            self._h5 = h5py.File(self.path, "r")
            self._pid = os.getpid()
        return self._h5

    def _read(self, key: str, lo: int, hi: int) -> np.ndarray:
        if self._mem is not None:
            return self._mem[key][lo:hi]
        return self._file()[key][lo:hi]

    def __getitem__(self, i: int) -> Graph:
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"index {i} out of range for {n} NLPs")
        lo, hi = int(self._var_offsets[i]), int(self._var_offsets[i + 1])
        edges = {}
        for t in self.edge_types:
            a, b = int(self._edge_offsets[t][i]), int(self._edge_offsets[t][i + 1])
            idx = torch.from_numpy(self._read(f"edges/{t}/index" if self._mem is None else f"edges/{t}", a, b)
                                   .astype(np.int64))
            idx = torch.where(idx >= 0, idx - lo, idx)
            if not self.by_subtype:
                edges[t] = idx
                continue
            codes = self._read(f"edges/{t}/subtype", a, b)
            for k, sub in enumerate(self.edge_subtypes[t]):
                sel = np.flatnonzero(codes == k)
                if len(sel):
                    edges[f"{t}/{sub}" if sub else t] = idx[torch.from_numpy(sel)]
        return Graph(
            x=torch.from_numpy(np.ascontiguousarray(self._read("features", lo, hi), dtype=np.float32)),
            y=torch.from_numpy(self._read("y", lo, hi).astype(np.float32)),
            t=torch.from_numpy(self._read("var_t", lo, hi).astype(np.int64)),
            var_class=torch.from_numpy(self._read("var_kind_class", lo, hi).astype(np.int64)),
            edges=edges,
            feasible=bool(self.feasible[i]),
            nlp_id=self.nlp_ids[i],
            index=i,
        )

    def close(self) -> None:
        if self._h5 is not None:
            self._h5.close()
            self._h5 = None

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


def collate_graphs(graphs: list[Graph], arity: Mapping[str, int] | None = None) -> GraphBatch:
    """Disjoint union of ``graphs``: local edge indices are shifted by each graph's variable offset.

    Within a constraint type, rows of different widths are padded with ``-1`` to the widest, or to
    ``arity[type]`` if that is wider (pass a fixed ``arity`` via :func:`functools.partial` when the
    model needs the same width for every batch and split; a cache's widths are the widest rows it
    contains, see ``FNLPDataset.edge_arity``).  Every edge type present in any graph, or named in
    ``arity``, appears in ``edges`` (possibly with 0 rows).
    """
    if not graphs:
        raise ValueError("collate_graphs: empty list")
    sizes = torch.tensor([g.num_nodes for g in graphs], dtype=torch.long)
    ptr = torch.zeros(len(graphs) + 1, dtype=torch.long)
    ptr[1:] = torch.cumsum(sizes, 0)
    arity = dict(arity or {})
    types: list[str] = list(arity)
    for g in graphs:
        types.extend(t for t in g.edges if t not in types)
    edges = {}
    for t in types:
        parts = [(g.edges[t], int(ptr[k])) for k, g in enumerate(graphs) if t in g.edges]
        w = max([int(e.shape[1]) for e, _ in parts] + [arity.get(t, 0)])
        rows = []
        for e, off in parts:
            shifted = torch.where(e >= 0, e + off, e)
            if e.shape[1] < w:
                shifted = torch.cat([shifted, torch.full((e.shape[0], w - e.shape[1]), -1, dtype=torch.long)], 1)
            rows.append(shifted)
        edges[t] = torch.cat(rows, 0) if rows else torch.full((0, w), -1, dtype=torch.long)
    return GraphBatch(
        x=torch.cat([g.x for g in graphs], 0),
        y=torch.cat([g.y for g in graphs], 0),
        batch=torch.repeat_interleave(torch.arange(len(graphs), dtype=torch.long), sizes),
        edges=edges,
        t=torch.cat([g.t for g in graphs], 0),
        var_class=torch.cat([g.var_class for g in graphs], 0),
        ptr=ptr,
        feasible=torch.tensor([float(g.feasible) for g in graphs], dtype=torch.float32),
        n_graphs=len(graphs),
        nlp_ids=[g.nlp_id for g in graphs],
    )

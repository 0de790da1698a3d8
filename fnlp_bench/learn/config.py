"""The hyperparameters of one training run (:class:`TrainConfig`) and each model's defaults
(:func:`default_config`: the config ``fnlp-bench train``, ``tune`` and ``reproduce`` start from).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

from fnlp_bench.errors import UserError
from fnlp_bench.learn.edge_types import EDGE_ARITY, SUBTYPE_EDGE_ARITY
from fnlp_bench.learn.encodings import MAX_ACTIONS
from fnlp_bench.learn.geometry import GEOMETRY_MODES

__all__ = ["TrainConfig", "default_config", "default_augment", "default_geometry", "DATASET_DEFAULTS"]

#: the integer fields' smallest values
_INT_MIN = {"hidden": 1, "rounds": 1, "layers": 1, "batch_size": 1, "epochs": 1, "patience": 0, "seed": 0,
            "threads": 0, "max_actions": 1}
#: the real fields' ranges: (low, low excluded, high excluded or None); all must be finite
_REAL_RANGE = {"lr": (0.0, True, None), "weight_decay": (0.0, False, None), "dropout": (0.0, False, 1.0),
               "ema": (0.0, False, 1.0),
               "grad_clip": (0.0, False, None), "infeasible_weight": (0.0, True, None)}


@dataclass
class TrainConfig:
    """Hyperparameters of one training run (CLI options and Optuna search space)."""

    model: str = "gnn"
    """Model name: ``gnn``, ``mlp`` or ``mlp-seq``."""
    hidden: int = 64
    """Width of every hidden layer (GNN feature/message size ``n_z = n_mu``; MLP width; GRU size)."""
    rounds: int = 4
    """GNN message-passing rounds K (ignored by the MLPs)."""
    layers: int = 2
    """Linear layers per MLP (GNN encoder/Message/Update/classifier; whole MLP baseline)."""
    dropout: float = 0.0
    """Dropout between hidden layers."""
    residual: bool = True
    """GNN: ``h <- h + Update([h, agg])`` instead of ``h <- Update([h, agg])``."""
    lr: float = 1e-3
    """Adam learning rate."""
    weight_decay: float = 0.0
    """AdamW weight decay."""
    batch_size: int = 16
    """NLPs per batch."""
    epochs: int = 100
    """Maximum number of epochs."""
    patience: int = 15
    """Stop after this many epochs without a better validation score (0 = never stop early)."""
    infeasible_weight: float | None = None
    """BCE weight of infeasible variables (y=0); None = n(y=1)/n(y=0) on the train part."""
    seed: int = 0
    """Seed of torch, numpy and the data order."""
    threads: int = 1
    """torch CPU threads (torch.set_num_threads; 0 = leave as is); 1 avoids OpenMP spin-waits on busy CPUs."""
    max_actions: int = MAX_ACTIONS
    """MLP baselines: padded length of the action sequence."""
    edge_arity: dict = field(default_factory=lambda: dict(EDGE_ARITY))
    """GNN: argument count per message-network key (fixed, so every split fits the model); keys are
    constraint types, or ``type/subtype`` (:data:`fnlp_bench.learn.edge_types.SUBTYPE_EDGE_ARITY`) with
    ``messages="subtype"``."""
    messages: str = "type"
    """GNN: one ``Message`` network per constraint ``type`` (``Collision``, ...) or per ``subtype``
    (``Collision/robot-object``, ``Kin/pick``, ...: one per mathematical function, paper §III-C)."""
    geometry: str = "absolute"
    """GNN: ``absolute`` (the paper: geometry only in ``z^0``), ``relative`` (each Message also reads
    the planar pose of every posed argument in the frame of every other one,
    :func:`fnlp_bench.learn.geometry.pair_geometry`) or ``invariant`` (``relative`` with the planar
    positions and yaws of ``z^0`` hidden from the encoder: exactly invariant under rigid motions)."""
    grad_clip: float = 5.0
    """Gradient-norm clip (0 = none)."""
    ema: float = 0.0
    """Decay of an exponential moving average of the weights, updated after every optimiser step
    (``torch.optim.swa_utils``; 0 = none).  With it, validation, early stopping and the saved model
    use the averaged weights, not the last step's."""
    augment: str = "none"
    """Training-time augmentation (GNN only, besides ``none``): ``half-turn`` (each training scene turned
    by π about the world z axis with probability 1/2, then moved by a small random rigid motion,
    :func:`fnlp_bench.learn.augment.half_turn_augment`), ``idle-robot`` (``half-turn``, then with probability 1/2 one
    more robot, idle and 3-4 m away, :func:`fnlp_bench.learn.augment.idle_robot_augment`; the GNN's
    default, :func:`default_augment`), ``idle-entities`` (``idle-robot``, then with probability 1/2
    one more block, idle and far away, :func:`fnlp_bench.learn.augment.idle_entities_augment`), ``sub-nlp``
    (with probability 1/2 per exactly labelled NLP, the NLP of a shorter sequence or of the scene
    without one unused entity, labels recomputed from its MIS, then ``idle-robot``;
    :func:`fnlp_bench.learn.augment.sub_nlp_augment`) or ``se2``
    (a random rigid motion of the plane, :func:`fnlp_bench.learn.augment.se2_augment`; it keeps the GNN
    from learning geometry at scale, see ``baselines/README.md``)."""
    device: str = "cpu"
    """torch device."""

    def __post_init__(self) -> None:
        self._check_values()
        if self.geometry not in GEOMETRY_MODES:
            raise UserError(f"unknown geometry {self.geometry!r}; use {' or '.join(GEOMETRY_MODES)}")
        if self.messages not in ("type", "subtype"):
            raise UserError(f"messages must be 'type' or 'subtype', got {self.messages!r}")
        if self.messages == "subtype" and self.edge_arity == EDGE_ARITY:
            self.edge_arity = dict(SUBTYPE_EDGE_ARITY)

    def _check_values(self) -> None:
        """A one-line UserError for a field of the wrong type or out of range (NaN, inf, lr <= 0, ...)."""
        for name, lo in _INT_MIN.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < lo:
                raise UserError(f"training option {name}: expected an integer >= {lo}, got {v!r}")
        for name, (lo, open_lo, hi) in _REAL_RANGE.items():
            v = getattr(self, name)
            if name == "infeasible_weight" and v is None:
                continue
            ok = (not isinstance(v, bool) and isinstance(v, numbers.Real) and math.isfinite(v)
                  and (v > lo if open_lo else v >= lo) and (hi is None or v < hi))
            if not ok:
                rng = f"{'>' if open_lo else '>='} {lo:g}" + (f" and < {hi:g}" if hi is not None else "")
                raise UserError(f"training option {name}: expected a finite number {rng}, got {v!r}")
        for name in ("model", "messages", "geometry", "augment", "device"):
            if not isinstance(getattr(self, name), str):
                raise UserError(f"training option {name}: expected a string, got {getattr(self, name)!r}")
        if not isinstance(self.residual, bool):
            raise UserError(f"training option residual: expected true or false, got {self.residual!r}")
        if not isinstance(self.edge_arity, dict):
            raise UserError(f"training option edge_arity: expected an object, got {self.edge_arity!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TrainConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise UserError(f"unknown training option(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
        return cls(**dict(d))

    def to_dict(self) -> dict:
        return asdict(self)


def default_augment(model: str) -> str:
    """The augmentation ``fnlp-bench train`` and ``reproduce`` use: ``idle-robot`` (the half turn plus,
    in half the scenes, an idle far robot) for the GNN, ``none`` for the MLP baselines (not
    implemented there: their entity and scene encodings would have to move too), which therefore
    train exactly as in the paper."""
    return "idle-robot" if str(model).lower() == "gnn" else "none"


def default_geometry(model: str) -> str:
    """The geometry ``fnlp-bench train``, ``tune`` and ``reproduce`` use: ``relative`` for the GNN (the
    pair geometry of each constraint's posed arguments enters its Message, a departure from the paper
    measured in ``baselines/README.md``), ``absolute`` for the MLP
    baselines (their only mode)."""
    return "relative" if str(model).lower() == "gnn" else "absolute"


#: the defaults a dataset version's leaderboard trains with where they differ from the models' own,
#: ``{dataset version: {model: {field: value}}}``; ``train`` and ``reproduce`` read it.  quick-v8: the
#: GNN validates and keeps a moving average of its weights (decided on a fresh Train draw, with
#: quick-v8's 768 training NLPs: leaderboard/quick-v7/NOTES.md, "GNN training options").
DATASET_DEFAULTS: dict[str, dict[str, dict[str, Any]]] = {"quick-v8": {"gnn": {"ema": 0.995}}}


def default_config(model: str, dataset: str | None = None, **overrides: Any) -> "TrainConfig":
    """:class:`TrainConfig` of ``model`` with its defaults (:func:`default_augment`,
    :func:`default_geometry`), then those of ``dataset`` (a versioned preset name, from
    :data:`DATASET_DEFAULTS`); ``overrides`` replace fields.  ``baselines/<model>.json`` is this with
    no dataset."""
    kw: dict[str, Any] = {"model": model, "augment": default_augment(model), "geometry": default_geometry(model)}
    if dataset is not None:
        kw.update(DATASET_DEFAULTS.get(str(dataset), {}).get(str(model).lower(), {}))
    kw.update(overrides)
    return TrainConfig(**kw)

"""The one registry of models: name -> builder (:data:`MODELS`).

:func:`build_model` builds a model by name from a :class:`~fnlp_bench.learn.config.TrainConfig` (or
a mapping of its fields); :data:`MODEL_NAMES` is what ``fnlp-bench train`` / ``tune`` accept and
what ``reproduce`` trains, in table order.  Every model returns one **logit per variable**;
``sigmoid(logit)`` is the predicted probability that the variable is *feasible* (``y = 1``: in no
minimal infeasible subgraph).
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

from torch import nn

from fnlp_bench.errors import UserError, suggest
from fnlp_bench.learn.encodings import MAX_ACTIONS
from fnlp_bench.learn.gnn import GNN
from fnlp_bench.learn.mlp import MLP, MLPSeq
from fnlp_bench.learn.rule import RuleModel

__all__ = ["MODELS", "MODEL_NAMES", "model_key", "build_model"]


def _get(cfg: Mapping[str, Any], key: str, default: Any) -> Any:
    """``cfg[key]``, or ``default`` where it is missing or ``None``."""
    return default if cfg.get(key) is None else cfg[key]


def _build_gnn(cfg: Mapping[str, Any]) -> nn.Module:
    return GNN(hidden=_get(cfg, "hidden", 64), rounds=_get(cfg, "rounds", 4), layers=_get(cfg, "layers", 2),
               edge_arity=_get(cfg, "edge_arity", None), residual=_get(cfg, "residual", True),
               dropout=_get(cfg, "dropout", 0.0), geometry=_get(cfg, "geometry", "absolute"))


def _build_mlp(cfg: Mapping[str, Any]) -> nn.Module:
    return MLP(hidden=_get(cfg, "hidden", 128), layers=_get(cfg, "layers", 3),
               max_actions=_get(cfg, "max_actions", MAX_ACTIONS), dropout=_get(cfg, "dropout", 0.0))


def _build_mlp_seq(cfg: Mapping[str, Any]) -> nn.Module:
    return MLPSeq(hidden=_get(cfg, "hidden", 128), layers=_get(cfg, "layers", 3),
                  max_actions=_get(cfg, "max_actions", MAX_ACTIONS), dropout=_get(cfg, "dropout", 0.0))


def _build_rule(cfg: Mapping[str, Any]) -> nn.Module:
    return RuleModel()  # the chosen rule is a buffer: fit_rule sets it, model.pt restores it


#: the models by name (table order): a builder from a mapping of ``TrainConfig`` fields.  ``rule``
#: is the symbolic baseline (:mod:`fnlp_bench.learn.rule`): it reads the MLP inputs and is
#: "trained" by choosing a rule on the validation part, not by gradient steps
MODELS: dict[str, Callable[[Mapping[str, Any]], nn.Module]] = {
    "gnn": _build_gnn, "mlp": _build_mlp, "mlp-seq": _build_mlp_seq, "rule": _build_rule}
MODEL_NAMES = tuple(MODELS)


def model_key(name: str) -> str:
    """The registry key of a model name (``MLP_SEQ`` -> ``mlp-seq``); unknown names raise ``UserError``."""
    key = name.lower().replace("_", "-")
    if key not in MODELS:
        raise UserError(f"unknown model {name!r}" + suggest(key, MODEL_NAMES))
    return key


def build_model(name: str, config: Any = None) -> nn.Module:
    """``gnn`` / ``mlp`` / ``mlp-seq`` / ``rule`` from a :class:`fnlp_bench.learn.config.TrainConfig` or a mapping of its fields.

    Reads ``hidden``, ``rounds``, ``layers``, ``dropout``, ``residual``, ``max_actions``,
    ``edge_arity`` and ``geometry`` when present (defaults otherwise).  Unknown names raise ``UserError``.
    """
    key = model_key(name)
    if config is None:
        cfg: dict = {}
    elif isinstance(config, Mapping):
        cfg = dict(config)
    else:
        cfg = dict(vars(config))
    return MODELS[key](cfg)

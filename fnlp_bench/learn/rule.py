"""The rule baseline: one-sentence symbolic rules that flag variables infeasible, chosen on validation.

The headline rule (issue #18): **"the giver's and receiver's configurations and the object's poses
at every handover keyframe are infeasible, everything else feasible"**.  A handover is action
``k`` (1-based) of the sequence, ``handover GIVER RECEIVER OBJ``; its keyframe is ``t = k``; the
variables it names are ``q[GIVER,k]``, ``q[RECEIVER,k]``, ``A[OBJ,k]`` and ``a[OBJ,k]``.  The
family :data:`RULES` holds that rule and a few one-sentence variants; *training* a rule run
(:func:`fit_rule`) scores each on the validation part of ``train`` only and keeps the one with the
highest balanced accuracy ``(acc_feasible + acc_infeasible) / 2`` (ties: the earlier rule in
:data:`RULES`).  Nothing is fitted to the train part, and test splits are never read.

:class:`RuleModel` is a parameter-free ``nn.Module`` on the MLP inputs (:class:`~fnlp_bench.learn.mlp.MLPBatch`:
``z̃`` holds each variable's keyframe ``t`` and entity descriptor, ``A`` each action's verb and the
descriptors of its robot, object and target; entities are matched by their descriptor, unique per
scene), so prediction, evaluation and scoring treat it like the other models.  It returns logits
``±RULE_LOGIT``: ``P(feasible) = sigmoid(-RULE_LOGIT) ≈ 0.05`` for a flagged variable, ``0.95``
otherwise — per-variable scores that Table II's CCA thresholds like any model's.  The chosen rule
is the module's buffer ``rule`` (saved in ``model.pt``) and is named in the run's ``metrics.json``.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np
import torch
from torch import nn

from fnlp_bench.learn.encodings import ENTITY_DIM, VERBS
from fnlp_bench.learn.mlp import MLPBatch
from fnlp_bench.nlp import FEATURE_DIM

__all__ = ["RULES", "RULE_LOGIT", "RuleModel", "rule_flags", "fit_rule"]

#: the family of rules, in preference order: name -> the rule in one sentence
RULES: dict[str, str] = {
    "handover": "the giver's and receiver's configurations and the object's poses at every handover keyframe "
                "are infeasible, everything else feasible",
    "handover-robots": "the giver's and receiver's configurations at every handover keyframe are infeasible, "
                       "everything else feasible",
    "handover-object": "the handed object's poses at every handover keyframe are infeasible, everything else "
                       "feasible",
    "handover-keyframe": "every variable of a handover keyframe is infeasible, everything else feasible",
    "all-feasible": "every variable is feasible",
}
RULE_LOGIT = 3.0  #: |logit| of a rule's prediction (P = 0.047 / 0.953)

_T = FEATURE_DIM  # column of the keyframe index t in z̃
_E = slice(FEATURE_DIM + 1, FEATURE_DIM + 1 + ENTITY_DIM)  # entity descriptor in z̃
_O = 1 + len(VERBS)  # first column of the acting robot's descriptor in an action row


def rule_flags(rule: str, batch: MLPBatch) -> torch.Tensor:
    """Bool ``(n_vars,)``: the variables ``rule`` (a key of :data:`RULES`) calls infeasible."""
    if rule not in RULES:
        raise ValueError(f"unknown rule {rule!r}; use one of {', '.join(RULES)}")
    z, acts = batch.z, batch.actions
    if rule == "all-feasible" or acts.shape[1] == 0:
        return torch.zeros(z.shape[0], dtype=torch.bool, device=z.device)
    a = acts[batch.batch]  # (n_vars, max_actions, ACTION_DIM): the actions of each variable's NLP
    k = torch.arange(1, acts.shape[1] + 1, device=z.device, dtype=z.dtype)
    at_handover = (a[:, :, 0] > 0.5) & (a[:, :, 1 + VERBS.index("handover")] > 0.5) & (z[:, None, _T] == k)
    ent = z[:, None, _E]

    def same(col: int) -> torch.Tensor:
        return (a[:, :, col:col + ENTITY_DIM] == ent).all(-1)

    giver, obj, receiver = same(_O), same(_O + ENTITY_DIM), same(_O + 2 * ENTITY_DIM)
    hit = {"handover": giver | receiver | obj, "handover-robots": giver | receiver, "handover-object": obj,
           "handover-keyframe": torch.ones_like(giver)}[rule]
    return (at_handover & hit).any(1)


class RuleModel(nn.Module):
    """The rule :data:`RULES` ``[rule]`` as a model: ``forward(z, actions, scene, batch) -> logits``."""

    def __init__(self, rule: str = "handover", **_) -> None:
        super().__init__()
        self.register_buffer("rule", torch.tensor(list(RULES).index(rule), dtype=torch.long))

    @property
    def rule_name(self) -> str:
        return list(RULES)[int(self.rule)]

    def forward(self, z: torch.Tensor, actions: torch.Tensor, scene: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
        b = MLPBatch(z=z, actions=actions, scene=scene, y=z.new_zeros(z.shape[0]), batch=batch,
                     ptr=batch.new_zeros(0), n_graphs=actions.shape[0], nlp_ids=[])
        flags = rule_flags(self.rule_name, b)
        return torch.where(flags, -RULE_LOGIT, RULE_LOGIT).to(z.dtype)


def _accuracies(flags: torch.Tensor, y: torch.Tensor) -> dict:
    pos = y >= 0.5
    n1, n0 = int(pos.sum()), int((~pos).sum())
    c1, c0 = int((pos & ~flags).sum()), int((~pos & flags).sum())
    acc1, acc0 = (c1 / n1 if n1 else None), (c0 / n0 if n0 else None)
    accs = [x for x in (acc1, acc0) if x is not None]
    return {"acc_feasible": acc1, "acc_infeasible": acc0, "balanced_acc": float(np.mean(accs)) if accs else None,
            "n_feasible": n1, "n_infeasible": n0}


def fit_rule(source, val_idx: Sequence[int], n_train: int) -> tuple[RuleModel, dict]:
    """Choose the rule of :data:`RULES` with the best balanced accuracy on the validation NLPs
    ``val_idx`` of ``source`` (an MLP source of the ``train`` split; ties and an empty validation
    part: the earlier rule).  Returns the model and the run's metrics: ``rule`` (chosen),
    ``rule_sentence``, ``validation`` (``{rule: accuracies}``), ``best`` (the chosen one's) and
    the fields every run records (``params`` 0, ``epochs_run`` 0, ...)."""
    t0 = time.perf_counter()
    scores: dict[str, dict] = {}
    if val_idx:
        b = source.batch(list(val_idx))
        for name in RULES:
            scores[name] = _accuracies(rule_flags(name, b), b.y)
    best = max(RULES, key=lambda r: (scores.get(r, {}).get("balanced_acc") or -1.0, -list(RULES).index(r)))
    model = RuleModel(best)
    metrics = {"model": "rule", "rule": best, "rule_sentence": RULES[best], "validation": scores,
               "best": scores.get(best, {}), "params": 0, "train_time_s": time.perf_counter() - t0,
               "epochs_run": 0, "best_epoch": 0, "n_train_nlps": int(n_train), "n_val_nlps": len(val_idx),
               "history": []}
    return model, metrics

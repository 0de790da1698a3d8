"""One training loop for the GNN, MLP and MLP-SEQ variable-feasibility classifiers (:func:`train`).

``train(config, data_dir, out_dir)`` trains on the *train part* of the ``train`` split and stops
early on its *validation part* (:func:`~fnlp_bench.learn.sources.split_train_val`).

Loss: weighted binary cross-entropy on the per-variable logits, target ``y_i`` (1 = feasible
variable).  Infeasible variables (``y = 0``) get weight ``w_0 = infeasible_weight``, feasible ones
weight 1; with ``infeasible_weight=None`` (default) ``w_0 = n(y=1) / n(y=0)`` counted over the
variables of the train part (inverse class frequency, so both classes weigh the same in total;
``w_0 = 1`` if there is no infeasible variable).  The loss of a batch is the weighted sum divided
by the sum of weights.

Determinism: ``torch.manual_seed(seed)`` and ``numpy`` seeding before the model is built, a
``numpy.random.default_rng(seed)`` permutation of the train NLPs per epoch, ``threads`` torch
threads.  Two runs with the same config, data and thread count give the same metrics.  The run
directory is written by :func:`~fnlp_bench.learn.checkpoint.save_run`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import torch
import torch.nn.functional as F
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from fnlp_bench.data import dataset_checksum
from fnlp_bench.errors import UserError
from fnlp_bench.learn.augment import AUGMENTATIONS, NEEDS_SUB_NLP_INFO
from fnlp_bench.learn.checkpoint import prepare_run_dir, save_run
from fnlp_bench.learn.config import TrainConfig
from fnlp_bench.learn.layers import count_parameters
from fnlp_bench.learn.provenance import code_version
from fnlp_bench.learn.registry import build_model, model_key
from fnlp_bench.learn.rule import fit_rule
from fnlp_bench.learn.sources import forward, load_source, split_train_val, to_device

__all__ = ["train", "weighted_bce"]


def weighted_bce(logits: torch.Tensor, y: torch.Tensor, w0: float) -> torch.Tensor:
    """Weighted BCE: weight ``w0`` on y=0 (infeasible) variables, 1 on y=1; sum / sum of weights."""
    w = torch.where(y < 0.5, torch.full_like(y, w0), torch.ones_like(y))
    return (F.binary_cross_entropy_with_logits(logits, y, reduction="none") * w).sum() / w.sum().clamp(min=1e-12)


def _batches(idx: list[int], size: int):
    for k in range(0, len(idx), size):
        yield idx[k:k + size]


@torch.no_grad()
def _evaluate(model, source, idx, config, w0) -> dict:
    model.eval()
    loss_sum, w_sum, n1, c1, n0, c0 = 0.0, 0.0, 0, 0, 0, 0
    for chunk in _batches(idx, max(config.batch_size, 64)):
        b = to_device(source.batch(chunk), config.device)
        logit = forward(model, b)
        y = b.y
        w = torch.where(y < 0.5, torch.full_like(y, w0), torch.ones_like(y))
        loss_sum += float((F.binary_cross_entropy_with_logits(logit, y, reduction="none") * w).sum())
        w_sum += float(w.sum())
        pred = torch.sigmoid(logit) >= 0.5
        pos = y >= 0.5
        n1 += int(pos.sum()); c1 += int((pred & pos).sum())
        n0 += int((~pos).sum()); c0 += int((~pred & ~pos).sum())
    acc1 = c1 / n1 if n1 else None
    acc0 = c0 / n0 if n0 else None
    accs = [a for a in (acc1, acc0) if a is not None]
    return {"loss": loss_sum / w_sum if w_sum else None, "acc_feasible": acc1, "acc_infeasible": acc0,
            "balanced_acc": float(np.mean(accs)) if accs else None, "n_feasible": n1, "n_infeasible": n0}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def train(config: TrainConfig, data_dir: Path | str, out_dir: Path | str, progress: bool = True,
          on_epoch: Callable[[dict], None] | None = None, overwrite: bool = False) -> dict:
    """Train ``config.model`` on ``data_dir``'s train split; write ``model.pt``, ``config.json``, ``metrics.json``.

    Returns ``{"model", "params", "train_time_s", "epochs_run", "best_epoch", "infeasible_weight",
    "n_train_nlps", "n_val_nlps", "best": {val metrics at best epoch}, "history": [per epoch:
    epoch, train_loss, val_loss, val_acc_feasible, val_acc_infeasible, val_balanced_acc, time_s],
    "out_dir", "data_dir", "data_checksum" (:func:`fnlp_bench.data.dataset_checksum` of ``data_dir``:
    the run's dataset, which :func:`~fnlp_bench.learn.checkpoint.check_run_data` compares before it is
    scored), "config"}``.  ``out_dir`` must be absent or empty, or a run folder with ``overwrite``:
    it is then cleared just before training starts (after the config and data are checked).
    The saved weights are those of the best validation epoch (highest balanced
    accuracy ``(acc_feasible + acc_infeasible) / 2``, ties to lower validation loss; the lowest
    validation loss if the validation part holds only one class; the last epoch if there is no
    validation part).  ``patience`` counts epochs since the best one.

    ``on_epoch`` (optional) is called with each epoch's history record (read it, do not change it)
    right after it is logged; an exception it raises (e.g. ``optuna.TrialPruned`` from
    :func:`~fnlp_bench.learn.tune.tune`'s pruner) stops training and propagates, and nothing is saved.
    ``train`` draws no random numbers for it: a hook that only reads leaves the run byte for byte the same.
    """
    if isinstance(config, Mapping):
        config = TrainConfig.from_dict(config)
    config.model = model_key(config.model)  # name check before any work
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    prepare_run_dir(out_dir, overwrite, clear=False)  # refuse a non-empty --out before any work
    if config.threads:
        torch.set_num_threads(int(config.threads))
    torch.manual_seed(config.seed)
    np.random.seed(config.seed % 2**32)
    rng = np.random.default_rng(config.seed)

    source = load_source(config, data_dir, "train")
    data_sha = dataset_checksum(data_dir)
    tr_idx, va_idx = split_train_val(source, data_dir)
    if not tr_idx:
        raise UserError(f"{data_dir}: the train split has no NLPs to train on")
    if config.model == "rule":  # no gradient steps: the rule is chosen on the validation part
        model, result = fit_rule(source, va_idx, len(tr_idx))
        prepare_run_dir(out_dir, overwrite)
        out_dir.mkdir(parents=True, exist_ok=True)
        result.update(out_dir=str(out_dir), data_dir=str(data_dir), data_checksum=data_sha, code=code_version(),
                      config=config.to_dict())
        save_run(out_dir, model, config, result)
        return result
    ys = torch.cat([source.labels(i) for i in tr_idx])
    n1, n0 = int((ys >= 0.5).sum()), int((ys < 0.5).sum())
    w0 = float(config.infeasible_weight) if config.infeasible_weight is not None else (n1 / n0 if n0 else 1.0)

    if config.augment != "none" and config.augment not in AUGMENTATIONS:
        raise UserError(f"unknown augmentation {config.augment!r}; use {', '.join(['none', *AUGMENTATIONS])}")
    if config.geometry != "absolute" and config.model != "gnn":
        raise UserError(f"geometry={config.geometry} is implemented for the gnn only, not {config.model}; "
                        "use geometry=absolute")
    if config.augment != "none" and config.model != "gnn":
        raise UserError(f"augment={config.augment} is implemented for the gnn only, not {config.model}; "
                        "use augment=none")
    aug_gen = torch.Generator().manual_seed(config.seed)
    augment = AUGMENTATIONS.get(config.augment)
    if config.augment in NEEDS_SUB_NLP_INFO:
        source.attach_sub_nlp_info(data_dir, "train")

    model = build_model(config.model, config).to(config.device)
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    # the weights that are validated and saved: the model's own, or their moving average
    averaged = (AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(config.ema), use_buffers=True)
                if config.ema else None)
    scored = model if averaged is None else averaged.module
    prepare_run_dir(out_dir, overwrite)
    out_dir.mkdir(parents=True, exist_ok=True)

    history, best_state, best_key, best_epoch, best_val = [], None, None, 0, {}
    stale = 0
    t0 = time.perf_counter()
    for epoch in range(1, config.epochs + 1):
        te = time.perf_counter()
        model.train()
        perm = [tr_idx[i] for i in rng.permutation(len(tr_idx))]
        loss_sum, n_b = 0.0, 0
        for chunk in _batches(perm, config.batch_size):
            b = source.batch(chunk)
            if augment is not None:
                b = augment(b, aug_gen)
            b = to_device(b, config.device)
            loss = weighted_bce(forward(model, b), b.y, w0)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if config.grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            opt.step()
            if averaged is not None:
                averaged.update_parameters(model)
            loss_sum += loss.item()
            n_b += 1
        val = _evaluate(scored, source, va_idx, config, w0) if va_idx else {}
        rec = {"epoch": epoch, "train_loss": loss_sum / max(n_b, 1), "val_loss": val.get("loss"),
               "val_acc_feasible": val.get("acc_feasible"), "val_acc_infeasible": val.get("acc_infeasible"),
               "val_balanced_acc": val.get("balanced_acc"), "time_s": time.perf_counter() - te}
        history.append(rec)
        if progress:
            f = lambda v: "-" if v is None else f"{v:.4f}"  # noqa: E731
            _log(f"[{config.model}] epoch {epoch:3d} train_loss {f(rec['train_loss'])} val_loss {f(rec['val_loss'])} "
                 f"val_acc (feasible {f(rec['val_acc_feasible'])}, infeasible {f(rec['val_acc_infeasible'])})")
        if on_epoch is not None:
            on_epoch(rec)
        if va_idx and val["n_feasible"] and val["n_infeasible"]:
            key = (val["balanced_acc"], -val["loss"])
        elif va_idx:  # one class only in the validation part: accuracy would reward a constant model
            key = (-val["loss"],)
        else:
            key = (epoch, 0.0)
        if best_key is None or key > best_key:
            best_key, best_epoch, best_val, stale = key, epoch, val, 0
            best_state = {k: v.detach().clone() for k, v in scored.state_dict().items()}
        else:
            stale += 1
            if config.patience and stale >= config.patience:
                break
    train_time = time.perf_counter() - t0
    model.load_state_dict(best_state)

    result = {
        "model": config.model, "params": count_parameters(model), "train_time_s": train_time,
        "epochs_run": len(history), "best_epoch": best_epoch, "infeasible_weight": w0,
        "n_train_nlps": len(tr_idx), "n_val_nlps": len(va_idx), "n_train_variables": {"feasible": n1, "infeasible": n0},
        "best": best_val, "history": history, "out_dir": str(out_dir), "data_dir": str(data_dir),
        "data_checksum": data_sha, "code": code_version(),
        "config": config.to_dict(),
    }
    save_run(out_dir, model, config, result)
    return result

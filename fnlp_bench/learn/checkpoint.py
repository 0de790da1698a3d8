"""A run directory: ``model.pt`` (plain ``state_dict`` via ``torch.save``; load it with
``torch.load(..., weights_only=True)``, as :func:`load_model` does), ``config.json`` (the
:class:`~fnlp_bench.learn.config.TrainConfig`) and ``metrics.json`` (the dict
:func:`~fnlp_bench.learn.train.train` returns, with the path and checksum of the dataset it was
trained on: ``data_dir``, ``data_checksum``), written by :func:`save_run`; its folder is prepared by
:func:`prepare_run_dir` (a non-empty one only with ``overwrite``, which clears it) and its dataset
checked by :func:`check_run_data` before it is scored.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path
from typing import Mapping

import torch

from fnlp_bench.errors import UserError
from fnlp_bench.learn.config import TrainConfig
from fnlp_bench.learn.registry import build_model

__all__ = ["CONFIG_NAME", "WEIGHTS_NAME", "METRICS_NAME", "save_run", "load_model", "prepare_run_dir",
           "run_data", "check_run_data"]

CONFIG_NAME, WEIGHTS_NAME, METRICS_NAME = "config.json", "model.pt", "metrics.json"
_RUN_FILES = (CONFIG_NAME, WEIGHTS_NAME, METRICS_NAME)


def prepare_run_dir(out_dir: Path | str, overwrite: bool = False, clear: bool = True) -> Path:
    """Check that ``out_dir`` can take a new run: absent or empty, or, with ``overwrite``, a run
    folder (it holds one of ``config.json``, ``model.pt``, ``metrics.json``), whose whole content is
    then deleted (so no stale ``evaluation.json`` outlives its model; ``clear=False``: only check).
    Anything else: UserError."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file, not a folder; give a new folder for the run")
    if not out.is_dir() or not any(out.iterdir()):
        return out
    if not overwrite:
        raise UserError(f"--out {out} is not empty; give a new folder, or --overwrite to delete its "
                        f"content and train there")
    if not any((out / f).exists() for f in _RUN_FILES):
        raise UserError(f"--out {out} is not a run folder (no {', '.join(_RUN_FILES)}); --overwrite only "
                        f"clears run folders, give a new folder")
    if not clear:
        return out
    for p in out.iterdir():
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
    return out


def save_run(out_dir: Path, model: torch.nn.Module, config: TrainConfig, metrics: Mapping) -> None:
    """Write ``model.pt`` (the model's current ``state_dict``), ``config.json`` and ``metrics.json``
    into ``out_dir``, in that order."""
    torch.save(model.state_dict(), out_dir / WEIGHTS_NAME)
    (out_dir / CONFIG_NAME).write_text(json.dumps(config.to_dict(), indent=2, sort_keys=True) + "\n")
    (out_dir / METRICS_NAME).write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")


def _read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as e:
        first = (str(e).splitlines() or [type(e).__name__])[0]
        raise UserError(f"{path}: not readable JSON ({first}); retrain the run with fnlp-bench train") from None


def _check_config_types(d: Mapping, path: Path) -> None:
    """Each field of ``d`` has the JSON type of the :class:`TrainConfig` default (ints for ints, any
    finite number for floats, ``None`` or a number for ``infeasible_weight``)."""
    defaults = TrainConfig()
    for f in dataclasses.fields(TrainConfig):
        if f.name not in d:
            continue
        v, ref = d[f.name], getattr(defaults, f.name)
        if f.name == "infeasible_weight":
            ok = v is None or (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v))
        elif isinstance(ref, bool):
            ok = isinstance(v, bool)
        elif isinstance(ref, int):
            ok = isinstance(v, int) and not isinstance(v, bool)
        elif isinstance(ref, float):
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        else:
            ok = isinstance(v, type(ref))
        if not ok:
            raise UserError(f"{path}: field {f.name} is {v!r} ({type(v).__name__}), not a "
                            f"{type(ref).__name__}; retrain the run with fnlp-bench train")


def load_model(run_dir: Path | str, device: str = "cpu") -> tuple[torch.nn.Module, TrainConfig]:
    """Rebuild the model of a run directory from ``config.json`` and ``model.pt`` (``weights_only=True``).

    A missing, unreadable or ill-typed ``config.json``, and a ``model.pt`` that is empty, not a
    ``state_dict`` of this config, or holds non-finite weights, are UserErrors naming the file."""
    run_dir = Path(run_dir)
    cfg_path, w_path = run_dir / CONFIG_NAME, run_dir / WEIGHTS_NAME
    if not cfg_path.is_file() or not w_path.is_file():
        raise UserError(f"{run_dir} is not a training run (needs {CONFIG_NAME} and {WEIGHTS_NAME}); "
                        f"train one with fnlp-bench train")
    d = _read_json(cfg_path)
    if not isinstance(d, dict):
        raise UserError(f"{cfg_path}: holds a JSON {type(d).__name__}, not a config object; retrain the run "
                        f"with fnlp-bench train")
    _check_config_types(d, cfg_path)
    try:
        config = TrainConfig.from_dict(d)
        config.device = device
        model = build_model(config.model, config)
    except UserError as e:
        raise UserError(f"{cfg_path}: {e}") from None
    except (TypeError, ValueError, KeyError) as e:
        raise UserError(f"{cfg_path}: not a valid training config ({type(e).__name__}: {e}); retrain the run "
                        f"with fnlp-bench train") from None
    try:
        state = torch.load(w_path, map_location=device, weights_only=True)
        model.load_state_dict(state)
    except Exception as e:  # noqa: BLE001  (torch raises many kinds here: EOFError, RuntimeError, pickle errors)
        first = (str(e).splitlines() or [type(e).__name__])[0]
        raise UserError(f"{w_path} does not hold the weights of this {config.model} config "
                        f"({first}); retrain with fnlp-bench train") from None
    bad = [k for k, v in state.items() if isinstance(v, torch.Tensor) and v.is_floating_point()
           and not bool(torch.isfinite(v).all())]
    if bad:
        raise UserError(f"{w_path}: non-finite weights in {', '.join(bad[:3])}; retrain with fnlp-bench train")
    model.to(device).eval()
    return model, config


def run_data(run_dir: Path | str) -> dict:
    """``{"data_dir", "data_checksum"}`` of the dataset a run was trained on (from its
    ``metrics.json``); ``data_checksum`` is None for a run that records none."""
    path = Path(run_dir) / METRICS_NAME
    if not path.is_file():
        return {"data_dir": None, "data_checksum": None}
    m = _read_json(path)
    if not isinstance(m, dict):
        raise UserError(f"{path}: holds a JSON {type(m).__name__}, not the metrics object; retrain the run")
    sha = m.get("data_checksum")
    if sha is not None and not isinstance(sha, str):
        raise UserError(f"{path}: data_checksum is {sha!r}, not a string; retrain the run")
    return {"data_dir": m.get("data_dir"), "data_checksum": sha}


def check_run_data(run_dir: Path | str, data_checksum: str, other_data: bool = False) -> dict:
    """Refuse (UserError) to score ``run_dir`` on a dataset of checksum ``data_checksum`` other than
    the one it was trained on (or when the run records none), unless ``other_data``.  Returns
    :func:`run_data` plus ``"same_data"`` (bool)."""
    rec = run_data(run_dir)
    same = rec["data_checksum"] == data_checksum
    if not same and not other_data:
        if rec["data_checksum"] is None:
            raise UserError(f"{run_dir} records no training dataset checksum (no {METRICS_NAME} data_checksum); "
                            f"retrain it, or pass --other-data to score it anyway")
        raise UserError(f"{run_dir} was trained on dataset {rec['data_checksum'][:12]} ({rec['data_dir']}), not "
                        f"on this one ({data_checksum[:12]}); pass --other-data to score it on other data")
    return {**rec, "same_data": same}

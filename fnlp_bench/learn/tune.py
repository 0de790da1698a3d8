"""Hyperparameter search with Optuna (:func:`tune`): TPE seeded per trial and a median pruner on the
validation curve, over :func:`~fnlp_bench.learn.train.train` runs; safe to run as several workers
over one storage.

Seeding (the choice this module makes for distributed studies): the sampler of trial number ``k``
of a study with seed ``S`` is a fresh ``TPESampler(seed=trial_seed(S, k))``
(:func:`trial_seed`: the first 32-bit word of ``numpy.random.SeedSequence([S, k])``).  Trial
numbers are handed out by the storage, one per trial across all workers, so parallel workers draw
from different random streams and explore different points, while the draws of trial ``k`` depend
only on ``S``, ``k`` and the trials finished before it: a single worker with the same seed, data
and threads reproduces the same trials, and resuming a study continues it as one longer run would.
No worker id (pid, hostname) enters, so nothing depends on where a worker runs.

Pruning: every epoch reports the validation balanced accuracy (:func:`epoch_value`) to the trial;
Optuna's ``MedianPruner`` stops a trial whose value at an epoch is below the median of the
finished trials' values at that epoch, once :data:`PRUNE_STARTUP_TRIALS` trials have finished and
from epoch :data:`PRUNE_WARMUP_EPOCHS` on.  A pruned trial is stored as ``PRUNED`` and saves no run.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import Callable, Mapping
from urllib.parse import urlsplit

import numpy as np
from tqdm import tqdm

from fnlp_bench.data import write_text_atomic
from fnlp_bench.errors import UserError
from fnlp_bench.learn.config import TrainConfig, default_config
from fnlp_bench.learn.registry import model_key
from fnlp_bench.learn.train import train

__all__ = ["tune", "trial_seed", "make_study", "epoch_value", "pruning_hook", "BEST_CONFIG_NAME",
           "PRUNE_STARTUP_TRIALS", "PRUNE_WARMUP_EPOCHS"]

#: the best trial's full training config, written into the tuning folder (``train --config`` reads it)
BEST_CONFIG_NAME = "best_config.json"
#: finished trials before the median pruner may prune
PRUNE_STARTUP_TRIALS = 5
#: first epoch at which the median pruner may prune
PRUNE_WARMUP_EPOCHS = 5
#: SQLite busy timeout (s) of the storage, so that workers sharing one file wait instead of failing
SQLITE_TIMEOUT_S = 60


def trial_seed(seed: int, number: int) -> int:
    """The TPE seed of trial ``number`` of a study seeded ``seed`` (a 32-bit integer)."""
    return int(np.random.SeedSequence([int(seed), int(number)]).generate_state(1)[0])


@functools.cache
def _sampler_class() -> type:
    import optuna  # lazy: slow to import, and only tuning needs it

    class TrialSeededTPESampler(optuna.samplers.BaseSampler):
        """Optuna's default ``TPESampler``, built afresh for each trial with seed ``trial_seed(seed, number)``."""

        def __init__(self, seed: int) -> None:
            self.seed = int(seed)
            self._current: tuple[int, optuna.samplers.TPESampler] | None = None

        def _tpe(self, trial) -> "optuna.samplers.TPESampler":
            if self._current is None or self._current[0] != trial.number:
                self._current = (trial.number, optuna.samplers.TPESampler(seed=trial_seed(self.seed, trial.number)))
            return self._current[1]

        def infer_relative_search_space(self, study, trial):
            return self._tpe(trial).infer_relative_search_space(study, trial)

        def sample_relative(self, study, trial, search_space):
            return self._tpe(trial).sample_relative(study, trial, search_space)

        def sample_independent(self, study, trial, param_name, param_distribution):
            return self._tpe(trial).sample_independent(study, trial, param_name, param_distribution)

        def before_trial(self, study, trial) -> None:
            self._tpe(trial).before_trial(study, trial)

        def after_trial(self, study, trial, state, values) -> None:
            self._tpe(trial).after_trial(study, trial, state, values)

    return TrialSeededTPESampler


def _open_storage(storage: str | None):
    """An Optuna storage for ``storage`` (None: in memory); bad URLs raise one-line UserErrors."""
    if storage is None:
        return None
    import optuna  # lazy: slow to import, and only tuning needs it
    import sqlalchemy.exc  # lazy: Optuna's database layer, needed only with Optuna

    hint = "give an Optuna storage URL such as sqlite:///runs/tune/optuna.db"
    is_sqlite = storage.startswith("sqlite:")
    if is_sqlite:
        path = urlsplit(storage).path[1:] if storage.startswith("sqlite:///") else ""
        if path and not Path(path).parent.is_dir():
            raise UserError(f"storage {storage!r}: folder {Path(path).parent} does not exist; create it or {hint}")
    for attempt in range(5):
        try:
            kw = {"engine_kwargs": {"connect_args": {"timeout": SQLITE_TIMEOUT_S}}} if is_sqlite else {}
            return optuna.storages.RDBStorage(storage, **kw)
        except sqlalchemy.exc.DBAPIError as e:  # e.g. two workers creating one database's tables at once: retry
            if attempt == 4:
                raise UserError(f"cannot open storage {storage!r} ({str(e).splitlines()[0]}); {hint}") from None
            time.sleep(0.5 * (attempt + 1))
        except Exception as e:  # noqa: BLE001 -- unparsable URL, unknown dialect, missing database driver
            raise UserError(f"cannot open storage {storage!r} ({str(e).splitlines()[0]}); {hint}") from None


def make_study(storage: str | None, study_name: str, seed: int = 0, prune: bool = True):
    """The Optuna study :func:`tune` optimises (created, or loaded if it exists): maximise, a
    trial-seeded TPE sampler (:func:`trial_seed`), the median pruner (or none with ``prune=False``).
    ``storage=None`` keeps the study in memory."""
    import optuna  # lazy: slow to import, and only tuning needs it

    if int(seed) < 0:
        raise UserError(f"the study seed must be >= 0, got {seed}")
    pruner = (optuna.pruners.MedianPruner(n_startup_trials=PRUNE_STARTUP_TRIALS, n_warmup_steps=PRUNE_WARMUP_EPOCHS)
              if prune else optuna.pruners.NopPruner())
    return optuna.create_study(study_name=study_name, storage=_open_storage(storage), direction="maximize",
                               load_if_exists=True, sampler=_sampler_class()(seed), pruner=pruner)


def epoch_value(rec: Mapping) -> float:
    """The value an epoch reports (and the trial maximises): the validation balanced accuracy, or
    minus the training loss where the train split has no validation part."""
    v = rec.get("val_balanced_acc")
    return float(v) if v is not None else -float(rec["train_loss"])


def pruning_hook(trial, on_value: Callable[[int, float], None] | None = None) -> Callable[[dict], None]:
    """The ``on_epoch`` hook of :func:`train` for ``trial``: report :func:`epoch_value` at step
    ``epoch``, raise ``optuna.TrialPruned`` where the study's pruner says so (the trial records
    ``pruned_at_epoch``).  ``on_value(epoch, value)`` is called first (a progress display)."""
    import optuna  # lazy: slow to import, and only tuning needs it

    def on_epoch(rec: dict) -> None:
        epoch, value = int(rec["epoch"]), epoch_value(rec)
        if on_value is not None:
            on_value(epoch, value)
        trial.report(value, step=epoch)
        if trial.should_prune():
            trial.set_user_attr("pruned_at_epoch", epoch)
            raise optuna.TrialPruned(f"epoch {epoch}: {value:.4f} is below the median of the finished trials")

    return on_epoch


def tune(model: str, data_dir: Path | str, trials: int, storage: str | None = None, study_name: str | None = None,
         out_dir: Path | str | None = None, base: TrainConfig | Mapping | None = None, progress: bool = False,
         seed: int | None = None, epochs: int | None = None, timeout: float | None = None,
         prune: bool = True) -> dict:
    """Optuna search maximising the validation balanced accuracy of :func:`train` (this worker's part).

    Search space: ``hidden`` ∈ {32, 64, 128}, ``layers`` ∈ [1, 3], ``rounds`` ∈ [2, 5] (GNN only),
    ``lr`` ∈ [1e-4, 1e-2] (log), ``weight_decay`` ∈ [1e-6, 1e-2] (log); other fields from ``base``
    (default: the model's :func:`~fnlp_bench.learn.config.default_config`), ``epochs`` replacing its
    epochs.  ``storage`` is any Optuna storage URL (default ``sqlite:///<out_dir>/optuna.db``, where
    ``out_dir`` defaults to ``runs/tune-<model>``); an existing study of that name is resumed, and
    several workers (processes, hosts) may run ``tune`` over one storage at once.  ``seed`` is the
    study seed (default ``base.seed``; see the module docstring for how each trial's sampler is
    seeded from it).  This worker runs ``trials`` trials, or fewer if ``timeout`` seconds have passed
    (no trial starts after it; the running one finishes).  Trials are pruned by the median rule unless
    ``prune=False``.  ``progress`` shows a bar over this worker's trials on stderr.

    Each trial trains into ``<out_dir>/trial-<number>`` and stores its full config as the user
    attribute ``config``; the study's best trial's config is written to
    ``<out_dir>/best_config.json`` (:data:`BEST_CONFIG_NAME`), a ready ``fnlp-bench train --config``.
    Returns ``{"study_name", "storage", "seed", "best_value", "best_params", "best_trial",
    "best_run_dir", "best_config", "n_trials", "n_complete", "n_pruned", "n_failed", "trials_run"}``
    (counts over the whole study; ``trials_run`` by this worker; the ``best_*`` are None while no
    trial has completed).
    """
    import optuna  # lazy: slow to import, and only tuning needs it

    name = model_key(model)
    if isinstance(base, Mapping):
        base = TrainConfig.from_dict(base)
    base = dataclasses.replace(base or default_config(name), model=name)
    if epochs is not None:
        base = dataclasses.replace(base, epochs=int(epochs))
    seed = base.seed if seed is None else int(seed)
    out = Path(out_dir) if out_dir is not None else Path("runs") / f"tune-{name}"
    out.mkdir(parents=True, exist_ok=True)
    storage = storage or f"sqlite:///{out.resolve()}/optuna.db"
    study_name = study_name or f"fnlp-{name}"

    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # the bar says what Optuna's INFO lines would
    study = make_study(storage, study_name, seed=seed, prune=prune)
    bar = tqdm(total=int(trials), unit="trial", desc=f"tune {study_name}", file=sys.stderr, disable=not progress)
    best, ran = {"text": "best -"}, [0]

    def objective(trial: "optuna.Trial") -> float:
        params = {
            "hidden": trial.suggest_categorical("hidden", [32, 64, 128]),
            "layers": trial.suggest_int("layers", 1, 3),
            "lr": trial.suggest_float("lr", 1e-4, 1e-2, log=True),
            "weight_decay": trial.suggest_float("weight_decay", 1e-6, 1e-2, log=True),
        }
        if name == "gnn":
            params["rounds"] = trial.suggest_int("rounds", 2, 5)
        cfg = dataclasses.replace(base, **params)
        trial.set_user_attr("config", cfg.to_dict())

        def show(epoch: int, value: float) -> None:
            bar.set_postfix_str(f"trial {trial.number} epoch {epoch} val {value:.4f}, {best['text']}")

        run_dir = out / f"trial-{trial.number:04d}"
        try:
            res = train(cfg, data_dir, run_dir, progress=False, overwrite=True,  # trial numbers are the study's
                        on_epoch=pruning_hook(trial, show if progress else None))
        except optuna.TrialPruned:
            if run_dir.is_dir() and not any(run_dir.iterdir()):
                run_dir.rmdir()  # a pruned trial leaves no (empty) run folder
            raise
        trial.set_user_attr("run_dir", res["out_dir"])
        trial.set_user_attr("train_time_s", res["train_time_s"])
        v = res["best"].get("balanced_acc")
        return float(v) if v is not None else -float(res["history"][-1]["train_loss"])

    def after(st: "optuna.Study", ft: "optuna.trial.FrozenTrial") -> None:
        ran[0] += 1
        if progress:
            if any(t.state == optuna.trial.TrialState.COMPLETE for t in st.get_trials(deepcopy=False)):
                bt = st.best_trial  # of the whole study: other workers' trials count too
                best["text"] = f"best {bt.value:.4f} (trial {bt.number})"
            bar.set_postfix_str(f"trial {ft.number} {ft.state.name.lower()}, {best['text']}")
            bar.update(1)

    try:
        study.optimize(objective, n_trials=int(trials), timeout=timeout, callbacks=[after])
    finally:
        bar.close()
        optuna.logging.set_verbosity(verbosity)
    return _summary(study, storage, seed, out, trials_run=ran[0])


def _summary(study, storage: str, seed: int, out: Path, trials_run: int) -> dict:
    """:func:`tune`'s result; writes the best trial's config to ``out / BEST_CONFIG_NAME``."""
    import optuna  # lazy: slow to import, and only tuning needs it

    states = [t.state for t in study.trials]
    S = optuna.trial.TrialState
    res = {"study_name": study.study_name, "storage": storage, "seed": seed, "best_value": None,
           "best_params": None, "best_trial": None, "best_run_dir": None, "best_config": None,
           "n_trials": len(states), "n_complete": states.count(S.COMPLETE), "n_pruned": states.count(S.PRUNED),
           "n_failed": states.count(S.FAIL), "trials_run": trials_run}
    if res["n_complete"]:
        bt = study.best_trial
        res.update(best_value=bt.value, best_params=bt.params, best_trial=bt.number,
                   best_run_dir=bt.user_attrs.get("run_dir"))
        cfg = bt.user_attrs.get("config")
        if cfg is not None:  # trials of studies from before this attribute existed have none
            path = out / BEST_CONFIG_NAME
            write_text_atomic(path, json.dumps(cfg, indent=2, sort_keys=True) + "\n")
            res["best_config"] = str(path)
    return res

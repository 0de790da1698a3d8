"""CLI commands on models: ``train``, ``evaluate``, ``tune``.

The hyperparameter options default to None: the model's :class:`~fnlp_bench.learn.TrainConfig`
defaults (:func:`~fnlp_bench.learn.default_config`, with the dataset version's
:data:`~fnlp_bench.learn.DATASET_DEFAULTS`) fill in what is not given, so they are written down
once, in the learn package.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional, Sequence

import typer

from fnlp_bench.cli.common import DATA_OPT, check_data, check_out_dir, emit
from fnlp_bench.data import dataset_preset
from fnlp_bench.errors import UserError, suggest

_DEFAULT = " Default: the model's, for the dataset's version (fnlp_bench.learn.default_config)."


def check_model(model: str, names: Sequence[str]) -> str:
    """``model`` if it is one of ``names``, else a one-line UserError with a suggestion."""
    if model not in names:
        raise UserError(f"unknown model {model!r}{suggest(model, names)}")
    return model


def read_config(path: Path) -> dict:
    """The fields of a JSON :class:`~fnlp_bench.learn.TrainConfig` file, or a one-line UserError."""
    try:
        cfg = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: no such config file; give a run's config.json or tune's best_config.json") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{path}: not a JSON config ({e}); give a run's config.json or tune's best_config.json") \
            from None
    if not isinstance(cfg, dict):
        raise UserError(f"{path}: a config file holds one JSON object of TrainConfig fields, not {type(cfg).__name__}")
    return cfg


def train(model: Optional[str] = typer.Option(None, help="gnn | mlp | mlp-seq | rule.  Default: --config's model, "
                                                  "else gnn."),
          data: Path = DATA_OPT,
          config: Optional[Path] = typer.Option(None, "--config", help="JSON TrainConfig to start from (a run's "
                                                "config.json, or tune's best_config.json); the options given "
                                                "here override its values, the model's defaults fill in the "
                                                "rest."),
          out: Path = typer.Option(None, "--out", help="Run folder (default runs/<model>-seed<seed>)."),
          seed: Optional[int] = typer.Option(None, min=0, help="Seed of torch, numpy and the data order." + _DEFAULT),
          epochs: Optional[int] = typer.Option(None, min=1, help="Most epochs." + _DEFAULT),
          hidden: Optional[int] = typer.Option(None, min=4, help="Width of the hidden layers." + _DEFAULT),
          rounds: Optional[int] = typer.Option(None, min=1, help="Message-passing rounds (GNN)." + _DEFAULT),
          lr: Optional[float] = typer.Option(None, help="Learning rate." + _DEFAULT),
          batch_size: Optional[int] = typer.Option(None, min=1, help="NLPs per batch." + _DEFAULT),
          patience: Optional[int] = typer.Option(None, min=1, help="Epochs without a better validation score "
                                                 "before stopping." + _DEFAULT),
          ema: Optional[float] = typer.Option(None, min=0.0, max=0.9999, help="Decay of the moving average of the "
                                              "weights that is validated and saved (0 = the last step's "
                                              "weights)." + _DEFAULT),
          augment: str = typer.Option(None, help="none | half-turn (each training scene turned by pi about "
                                                 "world z with probability 1/2, plus a small jitter) | idle-robot (half-turn, "
                                                 "then one more idle robot 3-4 m away in half the scenes) | idle-entities (idle-robot, "
                                                 "then one more idle far block in half the scenes) | sub-nlp (half the exactly labelled NLPs "
                                                 "cut to a shorter sequence or a scene without one unused entity, "
                                                 "labels from their MIS, then idle-robot) | se2 (random planar rigid "
                                                 "motions); GNN only.  Default: idle-robot for gnn, none "
                                                 "otherwise."),
          messages: Optional[str] = typer.Option(None, help="GNN: one Message network per constraint type, or per "
                                                 "subtype (type/subtype: Kin/pick, Collision/robot-object, ...)."
                                                 + _DEFAULT),
          geometry: str = typer.Option(None, help="GNN: absolute (the paper: geometry in z^0 only) | relative "
                                                  "(each Message also reads the planar pose of every posed "
                                                  "argument in the frame of every other one) | invariant "
                                                  "(relative, with z^0's planar positions and yaws hidden).  "
                                                  "Default: relative for gnn, absolute otherwise."),
          overwrite: bool = typer.Option(False, "--overwrite", help="Train into a non-empty run folder --out "
                                         "after deleting all of its content (evaluations included)."),
          progress: bool = typer.Option(True)) -> None:
    """Train a model on the dataset's train split (early stopping on its validation part).

    --out must be a new or empty folder (or a run folder, with --overwrite); the run records the
    dataset's checksum, and evaluate scores it only on that dataset unless --other-data."""
    from fnlp_bench.learn import MODEL_NAMES, TrainConfig, default_config, train as run  # lazy: torch

    start = read_config(config) if config is not None else {}
    if start:
        TrainConfig.from_dict(start)  # unknown or invalid fields: a UserError naming them
    model = check_model(model or start.get("model", "gnn"), MODEL_NAMES)
    given = {"seed": seed, "epochs": epochs, "hidden": hidden, "rounds": rounds, "lr": lr, "batch_size": batch_size,
             "patience": patience, "ema": ema, "messages": messages, "augment": augment, "geometry": geometry}
    # the model's defaults (with its dataset version's), then the config file, then the options given
    over = {**start, **{k: v for k, v in given.items() if v is not None}}
    fields = {k: v for k, v in over.items() if k != "model"}
    base = default_config(model, **fields)  # invalid options and --out are named before the data are read
    out = out or Path("runs") / f"{model}-seed{base.seed}"
    check_out_dir(out, "--out")
    cfg = default_config(model, dataset=dataset_preset(data), **fields)
    res = run(cfg, data, out, progress=progress, overwrite=overwrite)
    emit({k: v for k, v in res.items() if k != "history"})


def evaluate(run: Path = typer.Option(..., "--run", help="Run folder written by fnlp-bench train."),
             data: Path = DATA_OPT,
             threshold: float = typer.Option(0.5, min=0.0, max=1.0),
             other_data: bool = typer.Option(False, "--other-data", help="Score the run on a dataset other "
                                             "than the one it was trained on (written beside, to "
                                             "<run>/evaluation-<checksum>.json).")) -> None:
    """Tables I and II metrics of a trained run on every split (writes <run>/evaluation.json)."""
    if not (run / "model.pt").exists():
        raise UserError(f"{run}: no model.pt; train first with 'fnlp-bench train --out {run}'")
    check_data(data)
    from fnlp_bench.bench import evaluate_run  # lazy: torch

    emit(evaluate_run(run, data, threshold=threshold, write=True, other_data=other_data))


def tune(model: str = typer.Option("gnn", help="gnn | mlp | mlp-seq"),
         data: Path = DATA_OPT,
         trials: int = typer.Option(10, min=1, help="Trials this worker runs (each worker of a study runs its own)."),
         epochs: Optional[int] = typer.Option(None, min=1, help="Most epochs per trial." + _DEFAULT),
         timeout: Optional[float] = typer.Option(None, min=0, help="Seconds for this worker: no trial starts "
                                                 "after them (the running one finishes).  Default: no limit."),
         seed: Optional[int] = typer.Option(None, min=0, help="Study seed: trial k's sampler is seeded from "
                                            "(seed, k).  Default: the model config's training seed (0)."),
         prune: bool = typer.Option(True, "--prune/--no-prune", help="Median pruner on the validation curve."),
         storage: Optional[str] = typer.Option(None, help="Optuna storage URL shared by the workers (default "
                                               "sqlite:///<out>/optuna.db)."),
         out: Optional[Path] = typer.Option(None, "--out", help="Folder of the trial runs and best_config.json "
                                            "(default runs/tune-<model>)."),
         study: Optional[str] = typer.Option(None, help="Study name (default fnlp-<model>); an existing study "
                                             "is resumed."),
         progress: bool = typer.Option(True, "--progress/--no-progress", help="A bar over the trials on stderr.")
         ) -> None:
    """Hyperparameter search with Optuna over train runs; several workers may share one --storage.

    Maximises the validation balanced accuracy over hidden {32, 64, 128}, layers [1, 3], rounds [2, 5] (gnn),
    lr [1e-4, 1e-2] and weight_decay [1e-6, 1e-2] (log scales); the other fields are the model's defaults.

    Seeds: trial k's TPE sampler is seeded from (--seed, k), and the storage numbers the trials across workers:
    parallel workers (the same --storage URL and --study, on any hosts) explore different points, and one
    worker with the same --seed reproduces the same trials.

    Pruning: each epoch reports its validation score; a trial below the median of the finished trials at that
    epoch is stopped and stored as PRUNED (after 5 finished trials, from epoch 5 on).

    Output: trial k trains into <out>/trial-000k (a pruned one leaves none); the study's best config goes to
    <out>/best_config.json, ready for 'fnlp-bench train --config'; a JSON summary on stdout.
    """
    from fnlp_bench.learn import MODEL_NAMES, tune as run  # lazy: torch (and Optuna when it runs)

    check_model(model, MODEL_NAMES)
    if model == "rule":
        raise UserError("the rule baseline has no hyperparameters to tune (training chooses its rule on the "
                        "validation part); tune gnn, mlp or mlp-seq")
    check_out_dir(out, "--out")
    check_data(data)
    emit(run(model, data, trials, storage=storage, study_name=study, out_dir=out, progress=progress, seed=seed,
             epochs=epochs, timeout=timeout, prune=prune))


#: this module's commands, in help order
COMMANDS = (train, evaluate, tune)

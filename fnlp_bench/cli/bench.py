"""CLI commands of the benchmark: ``bench solve | extract | cache | generate | infer``, ``predict``, ``score``, ``report``,
``table3``, ``reproduce``."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from fnlp_bench.cli.common import (
    DATA_OPT, DEFAULT_LEADERBOARD, WORKERS_OPT, check_data, check_out_dir, check_out_file, emit,
)
from fnlp_bench.data import dataset_splits, get_preset
from fnlp_bench.errors import UserError

#: the ``bench`` command group
bench_app = typer.Typer(add_completion=False, no_args_is_help=True, help="Speed and trust benchmarks (JSON).")


@bench_app.command("solve")
def bench_solve(n: int = typer.Option(50, "--n", min=1, help="Random Train-size instances."),
                seed: int = typer.Option(0, min=0),
                trust: bool = typer.Option(True, help="Re-solve infeasible verdicts with 10x restarts, fresh seeds.")
                ) -> None:
    """Median / p90 verdict times at Train size (full NLPs and small subgraphs), trust of infeasible verdicts."""
    from fnlp_bench.bench import bench_solve as run  # lazy: the benchmark package imports torch

    emit(run(n=n, seed=seed, trust=trust))


@bench_app.command("extract")
def bench_extract(n: int = typer.Option(50, "--n", min=1, help="Random infeasible Train-size instances."),
                  seed: int = typer.Option(0, min=0), max_mis: int = typer.Option(10, min=1)) -> None:
    """Conflict-extraction cost: calls and times of deletion / QuickXplain / expert, labelling time."""
    from fnlp_bench.bench import bench_extract as run  # lazy: the benchmark package imports torch

    emit(run(n=n, seed=seed, max_mis=max_mis))


@bench_app.command("cache")
def bench_cache(n: int = typer.Option(1000, "--n", min=2, help="Ground-set size."),
                systems: int = typer.Option(5, min=1, help="Random systems per algorithm and MIS size."),
                seed: int = typer.Option(0, min=0)) -> None:
    """CachedOracle bookkeeping per verdict (us), with a trivial oracle: median / mean per algorithm."""
    from fnlp_bench.bench import bench_cache as run  # lazy: the benchmark package imports torch

    emit(run(n=n, systems=systems, seed=seed))


@bench_app.command("generate")
def bench_generate(preset: str = typer.Option("paper", help="Dataset preset (tiny | quick | paper or a versioned name)."),
                   limit: int = typer.Option(32, "--limit", min=1, help="First N NLPs of each split (whole shards)."),
                   workers: int = typer.Option(2, min=1, help="Worker processes."),
                   split: str = typer.Option("all", help="a split of the preset (train | test | blocks | robots | actions) or all"),
                   seed: int = typer.Option(0, min=0), out: Path = typer.Option(None, help="Keep the data here (an empty "
                                                                                   "or new folder); default: a temporary folder")) -> None:
    """Generation throughput (core-s per NLP, NLPs per core-minute) on a preset's first NLPs; projected wall time."""
    from fnlp_bench.bench import bench_generate as run  # lazy: the benchmark package imports torch

    splits = None if split == "all" else [split]  # None: the preset's own splits
    check_out_dir(out, "--out")
    emit(run(preset=preset, limit=limit, workers=workers, seed=seed, splits=splits, out=out))


@bench_app.command("infer")
def bench_infer(run: Path = typer.Option(..., "--run", help="Run folder written by fnlp-bench train."),
                data: Path = DATA_OPT,
                split: str = typer.Option("train"), repeats: int = typer.Option(5, min=1),
                batch_size: int = typer.Option(64, min=1), threads: int = typer.Option(1, min=1)) -> None:
    """Batched inference throughput (NLPs/s, median of repeats) of a trained run on one split."""
    from fnlp_bench.bench import bench_infer as go  # lazy: torch

    check_data(data)
    emit(go(run, data, split=split, repeats=repeats, batch_size=batch_size, threads=threads))


SPLIT_OPT = typer.Option(None, "--split", help="A split to write / score (repeat the option; 'val' = the "
                         "validation part of train). Default: every split of the dataset.")
OTHER_DATA_OPT = typer.Option(False, "--other-data", help="Use the run on a dataset other than the one it was "
                              "trained on (refused without it).")


def predict(run: Path = typer.Option(..., "--run", help="Run folder written by fnlp-bench train."),
            data: Path = DATA_OPT, split: Optional[List[str]] = SPLIT_OPT,
            out: Path = typer.Option(..., "--out", help="Predictions file to write (.parquet or .json)."),
            other_data: bool = OTHER_DATA_OPT) -> None:
    """Write a trained run's predictions file (the format fnlp-bench score reads; docs/metrics.md)."""
    from fnlp_bench.bench import predict_run, write_predictions  # lazy: torch

    if not (run / "model.pt").exists():
        raise UserError(f"{run}: no model.pt; train first with 'fnlp-bench train --out {run}'")
    check_out_file(out, "--out")
    check_data(data)
    preds = predict_run(run, data, split or None, other_data=other_data)
    path = write_predictions(preds, data, out)
    emit({"out": str(path), "splits": {s: len(p) for s, p in preds.items()},
          "rows": sum(len(y) for y in {k: v for p in preds.values() for k, v in p.items()}.values())})


def score(data: Path = DATA_OPT,
          predictions: Path = typer.Option(..., "--predictions", help="Predictions file (.parquet or .json; "
                                           "docs/metrics.md)."),
          split: Optional[List[str]] = SPLIT_OPT,
          name: Optional[str] = typer.Option(None, "--name", help="Model name on the leaderboard (default: the "
                                             "file's name without its suffix)."),
          who: Optional[str] = typer.Option(None, "--who", help="Who made the model and what it is (free text)."),
          seed: int = typer.Option(0, "--seed", min=0, help="The model's training seed (records of one name "
                                   "are averaged over seeds)."),
          leaderboard: Optional[Path] = typer.Option(None, "--leaderboard", help="Where the record goes "
                                                     "(<DIR>/runs/); default leaderboard/<versioned preset>."),
          record: bool = typer.Option(True, help="Write the leaderboard record (--no-record: only print).")) -> None:
    """Score a predictions file: Tables I-II metrics per split, and a leaderboard record."""
    from fnlp_bench.bench import (  # lazy: the benchmark package imports torch
        MODEL_TITLES, check_model_name, default_leaderboard, leaderboard_record, score_predictions, write_record,
    )

    check_data(data)
    name = check_model_name(name if name is not None else predictions.stem)
    if name in MODEL_TITLES:
        raise UserError(f"--name {name} is one of this package's baselines ({', '.join(MODEL_TITLES)}), whose "
                        f"records come from their runs; name the scored file's model otherwise, e.g. {name}-outside")
    evaluation = score_predictions(data, predictions, split or None)
    res = {"model": name, "who": who, "seed": seed, "predictions": str(predictions), "splits": evaluation}
    if record:
        board = leaderboard if leaderboard is not None else default_leaderboard(data)
        rec = leaderboard_record(None, data, evaluation, model=name, who=who, seed=seed, predictions=predictions)
        res["record"] = str(write_record(rec, board))
    emit(res)


def report(leaderboard: Path = typer.Option(DEFAULT_LEADERBOARD, "--leaderboard",
                                            help="Leaderboard folder (records in runs/, table3.json)."),
           data: Optional[Path] = typer.Option(None, "--data", help="Dataset folder for the figures (default: "
                                               "the records' own, if it still exists)."),
           fmt: str = typer.Option("png", "--format", help="Figure format: png (200 dpi) | pdf | svg.")) -> None:
    """Write Tables I-III (Markdown + CSV, mean ± std over seeds) and the figures."""
    from fnlp_bench.bench import report as run  # lazy: the benchmark package imports torch

    if not leaderboard.exists():
        raise UserError(f"{leaderboard}: no such leaderboard folder; run 'fnlp-bench reproduce' first")
    emit(run(leaderboard, data, fmt=fmt))


def table3(run: Path = typer.Option(..., "--run", help="A GNN run folder."),
           data: Path = DATA_OPT,
           n: int = typer.Option(3, "--n", min=1, help="Infeasible NLPs per split."),
           out: Path = typer.Option(DEFAULT_LEADERBOARD / "table3.json", "--out",
                                    help="Where to write the result (report reads <leaderboard>/table3.json)."),
           guard: bool = typer.Option(True, help="Every method re-checks its conflict from the one-smaller "
                                      "subgraphs' witnesses and repairs a refuted one (timed)."),
           other_data: bool = OTHER_DATA_OPT) -> None:
    """Table III: NLP solves and time to find one conflict, per method, normalised by GNN+g1."""
    from fnlp_bench.bench import run_table3, write_table3  # lazy: torch
    from fnlp_bench.bench.leaderboard import table_splits  # lazy: the benchmark package imports torch

    if not (run / "model.pt").exists():
        raise UserError(f"{run}: no model.pt; train a GNN first with 'fnlp-bench train --model gnn --out {run}'")
    check_out_file(out, "--out")
    check_data(data)
    res = run_table3(run, data, table_splits(dataset_splits(data)), n, guard=guard, other_data=other_data)
    write_table3(res, out)
    emit({"out": str(out), "table3": res["table3"]})


def reproduce(preset: str = typer.Option("quick", help="tiny | quick | paper"),
              root: Path = typer.Option(Path("."), "--root", help="Where data/, runs/, leaderboard/ go."),
              workers: int = WORKERS_OPT,
              seeds: Optional[int] = typer.Option(None, min=1, help="Training seeds per model (preset default)."),
              table3_n: Optional[int] = typer.Option(None, min=1, help="Table III NLPs per split (preset default)."),
              limit: Optional[int] = typer.Option(None, min=1, help="Only the first N NLPs of each split (see "
                                                  "generate --limit); folders get the suffix -first<N>."),
              progress: bool = typer.Option(True, help="Progress on stderr: the generation's bar, trainings "
                                            "n/N with an ETA, Table III per NLP."),
              tamp: bool = typer.Option(False, "--tamp", help="Also the planner table (paper §V-E): "
                                        "leaderboard/<preset>/tamp.{md,csv,json}.")
              ) -> None:
    """generate → train GNN, MLP, MLP-SEQ over seeds → evaluate → Table III → report (skips finished work)."""
    from fnlp_bench.bench import reproduce as run  # lazy: torch

    get_preset(preset)
    check_out_dir(root, "--root")
    emit(run(preset, root=root, workers=workers, seeds=seeds, table3_n=table3_n, limit=limit,
             progress=progress, tamp=tamp))


#: this module's top-level commands, in help order (the ``bench`` group: :data:`bench_app`)
COMMANDS = (predict, score, report, table3, reproduce)

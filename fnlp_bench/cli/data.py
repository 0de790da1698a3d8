"""CLI commands on datasets: ``generate``, ``info``, ``validate``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer
from tqdm import tqdm

from fnlp_bench.cli.common import QUICK, WORKERS_OPT, check_out_dir, emit
from fnlp_bench.data import (
    CONNECT_TIMEOUT_S, SPLITS, dataset_checksum, dataset_statistics, generate as generate_dataset, get_preset,
    load_manifest, validate as validate_dataset,
)
from fnlp_bench.errors import UserError


def generate(preset: str = typer.Option("quick", help="Dataset preset: tiny | quick | paper (or a versioned name)."),
             split: str = typer.Option("all", help="one split of the preset (train | test | blocks | robots | actions) or all"),
             out: Optional[Path] = typer.Option(None, "--out", help="Dataset folder (resumable); default "
                                                f"data/<versioned preset name> (data/{QUICK} for quick), "
                                                "where reproduce keeps it."),
             seed: int = typer.Option(0, min=0, help="Root seed of the dataset."),
             workers: int = WORKERS_OPT,
             scheduler: Optional[str] = typer.Option(None, help="Dask scheduler address (tcp://HOST:8786), or "
                                                     "'local' for a LocalCluster; see docs/cluster.md."),
             connect_timeout: float = typer.Option(CONNECT_TIMEOUT_S, min=0.1, help="Seconds for the --scheduler "
                                                   "address to answer and have a worker."),
             limit: Optional[int] = typer.Option(None, min=1, help="Only the first N NLPs of each split (whole "
                                                 "shards): a prefix of the preset; rerun with a larger N or none "
                                                 "to extend it."),
             progress: bool = typer.Option(True, help="Progress bar on stderr.")) -> None:
    """Generate (or resume) a labelled dataset: Parquet shards, HDF5 training caches, manifest."""
    p = get_preset(preset)
    out = out if out is not None else Path("data") / p.name
    splits = list(p.splits) if split == "all" else [split]
    for s in splits:
        if s not in SPLITS:
            raise UserError(f"unknown split {s!r}; use one of {', '.join(SPLITS)} or 'all'")
    check_out_dir(out, "--out")
    bar = cb = None
    if progress:
        bar = tqdm(total=None, unit="shard", desc=f"{p.name}", file=sys.stderr)

        def show(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.refresh()
        cb = show
    try:
        man = generate_dataset(p.name, splits, out, seed=seed, workers=workers, scheduler=scheduler, progress=cb,
                               limit=limit, connect_timeout=connect_timeout)
    finally:
        if bar is not None:
            bar.close()
    emit({"out": str(out), "preset": p.name, "seed": seed, "counts": man["counts"],
          **({"partial": man["partial"]} if "partial" in man else {}), "statistics": man["statistics"]})


def info(data: Path = typer.Argument(..., help="Dataset folder.")) -> None:
    """Dataset statistics: NLPs, infeasible share, sizes, MIS histograms, labelling cost."""
    man = load_manifest(data)
    emit({"dataset": str(data), "preset": man["config"]["preset"]["name"], "seed": man["config"]["seed"],
          "schema_version": man["schema_version"], "checksum": dataset_checksum(data), "counts": man["counts"],
          **({"partial": man["partial"]} if "partial" in man else {}),
          "statistics": dataset_statistics(data, splits=sorted(man["counts"]))})


def validate(data: Path = typer.Argument(..., help="Dataset folder."),
             sample: int = typer.Option(3, min=0, help="NLPs per split whose labels are re-certified.")) -> None:
    """Check checksums and schema, and re-certify a sample of labels with fresh solves."""
    emit(validate_dataset(data, sample=sample))


#: this module's commands, in help order
COMMANDS = (generate, info, validate)

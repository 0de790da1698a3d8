"""``fnlp-bench reproduce``: generate → train every model of the registry over seeds → evaluate → Table III → report.

The models are :data:`fnlp_bench.learn.MODEL_NAMES` (GNN, MLP, MLP-SEQ and the rule baseline, whose
"training" chooses a one-sentence rule on the validation part).  Every run is scored once on every
split; the tables show the held-out ``test`` split as their "Train" column (Table III runs on the
splits the tables show: ``test`` instead of ``train`` where the preset has it).

Every step skips work already done, so an interrupted run resumes where it stopped:

* the dataset is generated (or completed) in ``<root>/data/<preset>`` (resumable by shards);
* each (model, seed) trains into ``<root>/runs/<preset>/<model>-seed<k>`` unless its
  ``model.pt`` exists and was trained on this dataset with today's default config, then is
  evaluated unless its ``evaluation.json`` exists, and its leaderboard record is written;
* Table III (conflict extraction race) runs with the first GNN seed unless
  ``<leaderboard>/table3.json`` exists and was computed on the same data (dataset checksum) with
  the same trained GNN (sha256 of its ``model.pt``);
* with ``tamp=True`` (off by default; ``reproduce --tamp``) the planner table (paper §V-E,
  :mod:`fnlp_bench.bench.tamp`) runs with the first GNN seed on :data:`TAMP_PROBLEMS` of the preset
  family into ``<leaderboard>/tamp.{md,csv,json}`` unless its ``tamp.json`` exists for the same
  problem set, trained GNN, budget and planner settings (:data:`~fnlp_bench.plan.PLANNER_OPTIONS`);
* the report (tables and figures) is rebuilt from the leaderboard records.

Progress goes to stderr (stdout stays the one JSON document the CLI prints): a stage line per
stage, the generation's shard bar (the one ``fnlp-bench generate`` shows), ``train MODEL seed K
(n/N, ETA ...)`` per training, ``evaluate ...`` per evaluation, Table III's line per NLP and
method, and the report's file count.  The ETA of the training stage is the remaining runs times
the mean wall time (training plus evaluation) of the runs of the same model done in this call
(of any model before the first of that model).  ``progress=False`` keeps only the stage lines.
Progress never changes an output file.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path

from tqdm import tqdm

from fnlp_bench.bench.evaluator import evaluate_run
from fnlp_bench.bench.leaderboard import leaderboard_record, table_splits, write_record
from fnlp_bench.bench.report import report
from fnlp_bench.bench.table3 import model_checksum, run_table3, write_table3
from fnlp_bench.bench.tamp import TAMP_BUDGET_S, run_tamp, write_tamp
from fnlp_bench.data import dataset_checksum, generate, get_preset
from fnlp_bench.errors import UserError
from fnlp_bench.learn import MODEL_NAMES, TrainConfig, default_config, run_data, train
from fnlp_bench.plan import planner_options

__all__ = ["reproduce", "PLAN", "TAMP_PROBLEMS", "format_duration", "format_eta"]

#: planning problem set of the planner table (``tamp=True``) per preset family
TAMP_PROBLEMS = {"tiny": "tamp-mini-v2", "quick": "tamp-v2", "paper": "tamp-v2"}

#: seeds and Table-III sizes per preset family
PLAN = {"tiny": {"seeds": 2, "table3": 1, "epochs": 5},
        "quick": {"seeds": 3, "table3": 5, "epochs": 100},
        "paper": {"seeds": 5, "table3": 100, "epochs": 200}}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def format_duration(seconds: float) -> str:
    """``"1 h 02 min"``, ``"3 min 05 s"``, ``"42 s"``."""
    s = max(0, int(round(seconds)))
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s} s"


def format_eta(seconds: float | None) -> str:
    """``"ETA 3 min 05 s"`` (:func:`format_duration`); ``"ETA unknown"`` for None."""
    return "ETA unknown" if seconds is None else f"ETA {format_duration(seconds)}"


def _eta(todo: list[str], done: dict[str, list[float]]) -> float | None:
    """Seconds left for the runs of ``todo`` (model names), from the wall times ``done`` per model."""
    every = [t for ts in done.values() for t in ts]
    if not every:
        return None
    mean_all = sum(every) / len(every)
    return sum(sum(done[m]) / len(done[m]) if done.get(m) else mean_all for m in todo)


@contextlib.contextmanager
def _shard_bar(enabled: bool, desc: str):
    """A tqdm bar over shards on stderr, as ``fnlp-bench generate`` shows; yields generate's callback."""
    if not enabled:
        yield None
        return
    bar = tqdm(total=None, unit="shard", desc=desc, file=sys.stderr)

    def show(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()
    try:
        yield show
    finally:
        bar.close()


def _trained_on(run: Path) -> str | None:
    """The dataset checksum ``run`` records (None: none, or an unreadable record)."""
    try:
        return run_data(run)["data_checksum"]
    except UserError:
        return None


def _trained_with(run: Path) -> dict | None:
    """The training config ``run`` records, its missing fields filled with their defaults as they read
    today (None: none, or an unreadable one)."""
    try:
        return TrainConfig.from_dict(json.loads((run / "config.json").read_text())).to_dict()
    except (OSError, ValueError, TypeError, UserError):
        return None


def reproduce(preset_name: str, root: Path = Path("."), workers: int = 2, seeds: int | None = None,
              leaderboard: Path | None = None, table3_n: int | None = None, limit: int | None = None,
              progress: bool = True, tamp: bool = False) -> dict:
    """Run (or resume) the whole pipeline of a preset under ``root``.

    ``limit`` runs it on the first ``limit`` NLPs of each split (``generate --limit``): folders are
    then named ``<preset>-first<limit>`` so that its runs and tables never mix with the full preset's.
    """
    preset = get_preset(preset_name)
    family = preset.name.split("-")[0]
    plan = PLAN[family]
    n_seeds = seeds or plan["seeds"]
    tag = preset.name if limit is None else f"{preset.name}-first{int(limit)}"
    data = root / "data" / tag
    runs = root / "runs" / tag
    board = leaderboard or (root / "leaderboard" / tag)
    board.mkdir(parents=True, exist_ok=True)

    if (data / "manifest.json").exists():
        _log(f"[1/4] dataset {data}: complete, skipped")
    else:
        _log(f"[1/4] generating {preset.name} into {data}")
        with _shard_bar(progress, preset.name) as cb:
            generate(preset.name, list(preset.splits), data, seed=0, workers=workers, limit=limit, progress=cb)

    data_sha = dataset_checksum(data)  # evaluations of other data are redone
    _log("[2/4] training and evaluating " + ", ".join(MODEL_NAMES) + f" over {n_seeds} seeds")
    jobs = [(model, s) for model in MODEL_NAMES for s in range(n_seeds)]
    # a run is done when trained on this data with today's config (a run of other data or another
    # config, or of none recorded, is retrained)
    configs = {(m, s): default_config(m, preset.name, seed=s, epochs=plan["epochs"]) for m, s in jobs}
    done = {(m, s): (runs / f"{m}-seed{s}" / "model.pt").exists()
            and _trained_on(runs / f"{m}-seed{s}") == data_sha
            and _trained_with(runs / f"{m}-seed{s}") == configs[(m, s)].to_dict() for m, s in jobs}
    to_train = [j for j in jobs if not done[j]]
    if len(to_train) < len(jobs):
        _log(f"  {len(jobs) - len(to_train)} of {len(jobs)} runs already trained, skipped")
    walls: dict[str, list[float]] = {}
    for model, s in jobs:
        run = runs / f"{model}-seed{s}"
        t0 = time.perf_counter()
        trained = not done[(model, s)]
        if trained:
            n = to_train.index((model, s)) + 1
            eta = _eta([m for m, _ in to_train[n - 1:]], walls) if progress else None
            _log(f"  train {model} seed {s}" + (f" ({n}/{len(to_train)}, {format_eta(eta)})" if progress else ""))
            train(configs[(model, s)], data, run, progress=False, overwrite=True)
        ev_file, ev_sha = run / "evaluation.json", run / "evaluation.dataset"
        if ev_file.exists() and ev_sha.exists() and ev_sha.read_text().strip() == data_sha:
            ev = json.loads(ev_file.read_text())
        else:
            _log(f"  evaluate {model} seed {s}")
            ev = evaluate_run(run, data, write=True)
        write_record(leaderboard_record(run, data, ev), board)
        if trained:
            walls.setdefault(model, []).append(time.perf_counter() - t0)
    if progress and to_train:
        total = sum(t for ts in walls.values() for t in ts)
        _log(f"  {len(to_train)} runs trained and evaluated in {format_duration(total)}")

    t3 = board / "table3.json"
    done3 = json.loads(t3.read_text()) if t3.exists() else {}
    if done3.get("dataset_sha256") == data_sha and done3.get("gnn_model_sha256") == model_checksum(runs / "gnn-seed0"):
        _log("[3/4] Table III: done, skipped")
    else:
        n = table3_n or plan["table3"]
        _log(f"[3/4] Table III on {n} infeasible NLPs per split")
        with contextlib.redirect_stdout(sys.stderr):  # its per-NLP progress lines print to stdout
            res = run_table3(runs / "gnn-seed0", data, table_splits(preset.splits), n, progress=progress)
        write_table3(res, t3)

    if tamp:
        tj, problems = board / "tamp.json", TAMP_PROBLEMS[family]
        done_t = json.loads(tj.read_text()) if tj.exists() else {}
        gnn_sha = model_checksum(runs / "gnn-seed0")
        if (done_t.get("problems") == problems and done_t.get("gnn_model_sha256") == gnn_sha
                and done_t.get("time_budget_s") == TAMP_BUDGET_S
                and done_t.get("planner_options") == planner_options()):
            _log("[3/4] planner table: done, skipped")
        else:
            _log(f"[3/4] planner table on {problems}")
            res = run_tamp(runs / "gnn-seed0", problems, ("gnn+e", "gnn+g1", "expert", "general2"),
                           time_budget_s=TAMP_BUDGET_S, workers=workers, progress=_log if progress else None)
            write_tamp(res, board.parent, board.name)

    _log("[4/4] report")
    out = report(board, data)
    if progress:
        _log(f"  report: {len(out)} files in {board}")
    return {"preset": preset.name, "data": str(data), "runs": str(runs), "leaderboard": str(board), "report": out}

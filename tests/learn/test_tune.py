"""Tests for fnlp_bench.learn.tune (seeding, pruning, storage errors, best config) and the ``tune`` and
``train --config`` commands, including two worker processes over one SQLite file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
import sqlalchemy.exc
from typer.testing import CliRunner

import fnlp_bench.cli.learn as cli_learn
import fnlp_bench.learn as learn
from fnlp_bench.cli import app, main
from fnlp_bench.errors import UserError
from fnlp_bench.learn import TrainConfig, default_config, train, tune
from fnlp_bench.learn.tune import (
    BEST_CONFIG_NAME, PRUNE_STARTUP_TRIALS, PRUNE_WARMUP_EPOCHS, epoch_value, make_study, pruning_hook, trial_seed,
)

from test_models import write_synthetic_dataset

PRUNED, COMPLETE = optuna.trial.TrialState.PRUNED, optuna.trial.TrialState.COMPLETE


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("synth")
    write_synthetic_dataset(d, n_train=12, n_test=4, val_fraction=0.25)
    return d


def _fast(model: str, **kw) -> TrainConfig:
    base = dict(model=model, hidden=16, rounds=2, layers=2, epochs=6, patience=0, batch_size=4, lr=3e-3, seed=7)
    base.update(kw)
    return TrainConfig(**base)


def _params(storage: str, name: str) -> list[dict]:
    return [t.params for t in optuna.load_study(study_name=name, storage=storage).trials]


# ----------------------------------------------------------------------------------------------
# Study: storage, seeds, resume
# ----------------------------------------------------------------------------------------------
def test_tune_sqlite(data, tmp_path):
    out = tmp_path / "tune"
    r = tune("mlp", data, trials=2, out_dir=out, base=_fast("mlp", epochs=2))
    assert r["n_trials"] == 2 and r["storage"] == f"sqlite:///{out.resolve()}/optuna.db"
    assert (out / "optuna.db").is_file() and set(r["best_params"]) >= {"hidden", "lr"}
    r2 = tune("mlp", data, trials=1, storage=r["storage"], study_name=r["study_name"], out_dir=out,
              base=_fast("mlp", epochs=2))
    assert r2["n_trials"] == 3  # resumed
    assert r2["trials_run"] == 1 and r2["n_complete"] == 3 and r2["n_pruned"] == r2["n_failed"] == 0


def test_trial_seed_is_a_deterministic_32_bit_function_of_seed_and_number():
    seeds = {(s, k): trial_seed(s, k) for s in range(3) for k in range(50)}
    assert len(set(seeds.values())) == len(seeds)  # distinct streams per (study seed, trial number)
    assert all(0 <= v < 2**32 for v in seeds.values())
    assert trial_seed(2, 7) == seeds[(2, 7)]


def test_one_worker_reproduces_its_trials_and_a_resumed_study_continues_them(data, tmp_path):
    base = _fast("mlp", epochs=1)
    a, b, c = (f"sqlite:///{tmp_path}/{n}.db" for n in "abc")
    ra = tune("mlp", data, trials=3, storage=a, study_name="s", out_dir=tmp_path / "a", base=base, seed=5)
    tune("mlp", data, trials=2, storage=b, study_name="s", out_dir=tmp_path / "b", base=base, seed=5)
    rb = tune("mlp", data, trials=1, storage=b, study_name="s", out_dir=tmp_path / "b", base=base, seed=5)
    tune("mlp", data, trials=1, storage=c, study_name="s", out_dir=tmp_path / "c", base=base, seed=6)
    assert _params(a, "s") == _params(b, "s") and len({json.dumps(p) for p in _params(a, "s")}) == 3
    assert (ra["best_value"], ra["best_params"]) == (rb["best_value"], rb["best_params"])  # training too
    assert _params(c, "s")[0] != _params(a, "s")[0]  # another study seed, another first point
    assert ra["seed"] == 5 and rb["n_trials"] == 3


def test_timeout_starts_no_trial_after_it_and_no_best_means_no_config(data, tmp_path):
    r = tune("mlp", data, trials=3, out_dir=tmp_path, base=_fast("mlp", epochs=1), timeout=0)
    assert r["trials_run"] == r["n_trials"] == 0 and r["best_value"] is None and r["best_config"] is None
    assert not (tmp_path / BEST_CONFIG_NAME).exists()


def test_bad_storage_is_a_one_line_user_error(tmp_path):
    with pytest.raises(UserError, match="cannot open storage 'not-a-url'"):
        make_study("not-a-url", "s")
    with pytest.raises(UserError, match="cannot open storage 'nosuchdb://h/x'"):
        make_study("nosuchdb://h/x", "s")
    with pytest.raises(UserError, match="does not exist"):
        make_study(f"sqlite:///{tmp_path}/missing/x.db", "s")
    with pytest.raises(UserError, match="seed must be >= 0"):
        make_study(None, "s", seed=-1)


def test_bad_storage_url_exits_2_with_one_error_line(data, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["fnlp-bench", "tune", "--model", "mlp", "--data", str(data), "--trials", "1",
                                      "--storage", "nosuchdb://h/x", "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: cannot open storage 'nosuchdb://h/x'"), cap.err
    assert cap.out == ""


def test_storage_opening_retries_a_race_between_workers(tmp_path, monkeypatch):
    calls = []

    class Flaky(optuna.storages.RDBStorage):
        def __init__(self, url, **kw):
            calls.append(url)
            if len(calls) == 1:  # what the second of two workers creating one SQLite file at once saw
                raise sqlalchemy.exc.IntegrityError("INSERT INTO alembic_version", {}, Exception("UNIQUE failed"))
            super().__init__(url, **kw)

    monkeypatch.setattr(optuna.storages, "RDBStorage", Flaky)
    study = make_study(f"sqlite:///{tmp_path}/r.db", "s")
    assert len(calls) == 2 and study.study_name == "s"


# ----------------------------------------------------------------------------------------------
# Pruning (a synthetic objective through the hook tune gives train)
# ----------------------------------------------------------------------------------------------
def _curve(level: float, epochs: int = 8, seen: list | None = None):
    def objective(trial):
        hook = pruning_hook(trial, (lambda e, v: seen.append((e, v))) if seen is not None else None)
        for e in range(1, epochs + 1):
            hook({"epoch": e, "val_balanced_acc": level, "train_loss": 1.0})
        return level
    return objective


def test_median_pruner_prunes_a_curve_below_the_median():
    study = make_study(None, "synthetic", seed=0)
    study.optimize(_curve(0.8), n_trials=1)
    study.optimize(_curve(0.1), n_trials=1)  # worse, but too few finished trials to compare with
    assert study.trials[-1].state == COMPLETE
    for k in range(PRUNE_STARTUP_TRIALS - 2):
        study.optimize(_curve(0.7 + 0.05 * k), n_trials=1)
    seen = []
    study.optimize(_curve(0.5, seen=seen), n_trials=1)  # below the median at every epoch
    bad = study.trials[-1]
    assert bad.state == PRUNED and bad.user_attrs["pruned_at_epoch"] == PRUNE_WARMUP_EPOCHS
    assert [e for e, _ in seen] == list(range(1, PRUNE_WARMUP_EPOCHS + 1))  # not pruned during the warm-up
    study.optimize(_curve(0.9), n_trials=1)
    assert study.trials[-1].state == COMPLETE and study.best_value == 0.9
    nop = make_study(None, "no-prune", seed=0, prune=False)
    for lv in (0.8,) * PRUNE_STARTUP_TRIALS + (0.1,):
        nop.optimize(_curve(lv), n_trials=1)
    assert all(t.state == COMPLETE for t in nop.trials)


def test_epoch_value_is_the_validation_score_else_minus_the_training_loss():
    assert epoch_value({"val_balanced_acc": 0.75, "train_loss": 0.3}) == 0.75
    assert epoch_value({"val_balanced_acc": None, "train_loss": 0.3}) == -0.3


def test_train_hook_reads_each_epoch_and_leaves_the_run_unchanged(data, tmp_path):
    cfg = _fast("mlp", epochs=3)
    seen = []
    r1 = train(cfg, data, tmp_path / "plain", progress=False)
    r2 = train(cfg, data, tmp_path / "hooked", progress=False, on_epoch=lambda rec: seen.append(dict(rec)))
    assert [h["epoch"] for h in seen] == [1, 2, 3] and seen == r2["history"]
    strip = lambda hs: [{k: v for k, v in h.items() if k != "time_s"} for h in hs]  # noqa: E731
    assert strip(r1["history"]) == strip(r2["history"])
    assert (tmp_path / "plain" / "model.pt").read_bytes() == (tmp_path / "hooked" / "model.pt").read_bytes()

    def stop(rec):
        if rec["epoch"] == 2:
            raise optuna.TrialPruned("stop")

    with pytest.raises(optuna.TrialPruned):
        train(cfg, data, tmp_path / "stopped", progress=False, on_epoch=stop)
    assert not (tmp_path / "stopped" / "model.pt").exists()


# ----------------------------------------------------------------------------------------------
# Two workers over one SQLite file, then train --config on the best trial's config
# ----------------------------------------------------------------------------------------------
def test_two_worker_processes_over_one_sqlite_file_explore_four_points(data, tmp_path):
    storage, out = f"sqlite:///{tmp_path}/study.db", tmp_path / "tune"
    cmd = [sys.executable, "-m", "fnlp_bench", "tune", "--model", "mlp", "--data", str(data), "--trials", "2",
           "--epochs", "1", "--storage", storage, "--study", "dist", "--out", str(out), "--seed", "3"]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for _ in range(2)]
    results = [p.communicate(timeout=600) for p in procs]
    for p, (stdout, stderr) in zip(procs, results):
        assert p.returncode == 0, stderr
        assert json.loads(stdout)["trials_run"] == 2  # stdout: one JSON document
        assert "tune dist" in stderr and "Traceback" not in stderr  # the progress bar
    study = optuna.load_study(study_name="dist", storage=storage)
    assert len(study.trials) == 4 and all(t.state == COMPLETE for t in study.trials)
    assert len({json.dumps(t.params, sort_keys=True) for t in study.trials}) == 4

    best = json.loads((out / BEST_CONFIG_NAME).read_text())
    bt = study.best_trial
    assert best == TrainConfig.from_dict({**default_config("mlp", epochs=1).to_dict(), **bt.params}).to_dict()
    run = tmp_path / "best-run"
    r = CliRunner().invoke(app, ["train", "--config", str(out / BEST_CONFIG_NAME), "--data", str(data),
                                 "--out", str(run), "--epochs", "1", "--no-progress"])
    assert r.exit_code == 0, r.output
    assert json.loads((run / "config.json").read_text()) == best and (run / "model.pt").is_file()


# ----------------------------------------------------------------------------------------------
# train --config
# ----------------------------------------------------------------------------------------------
def test_train_config_file_is_overridden_by_explicit_options(monkeypatch, tmp_path):
    seen = []
    monkeypatch.setattr(learn, "train", lambda cfg, data, out, progress, overwrite=False: seen.append((cfg, out)) or {"ok": 1})
    monkeypatch.setattr(cli_learn, "dataset_preset", lambda data: "quick-v7")
    f = tmp_path / "c.json"
    f.write_text(json.dumps({"model": "mlp", "hidden": 16, "lr": 0.01, "seed": 4}))
    for args in ([], ["--lr", "0.02"], ["--model", "gnn"]):
        r = CliRunner().invoke(app, ["train", "--config", str(f), "--data", str(tmp_path), *args])
        assert r.exit_code == 0, r.output
    assert seen[0] == (default_config("mlp", hidden=16, lr=0.01, seed=4), Path("runs") / "mlp-seed4")
    assert seen[1][0] == default_config("mlp", hidden=16, lr=0.02, seed=4)
    assert seen[2][0] == default_config("gnn", hidden=16, lr=0.01, seed=4)


@pytest.mark.parametrize("text, fragment", [(None, "no such config file"), ("{", "not a JSON config"),
                                            ("[1]", "one JSON object"), ('{"hiden": 3}', "unknown training option")])
def test_train_config_file_errors(tmp_path, text, fragment):
    f = tmp_path / "c.json"
    if text is not None:
        f.write_text(text)
    with pytest.raises(UserError, match=fragment):
        cli_learn.train(model=None, data=tmp_path, config=f, out=None, seed=None, epochs=None, hidden=None,
                        rounds=None, lr=None, batch_size=None, patience=None, augment=None, messages=None,
                        geometry=None, progress=False)

"""``reproduce``'s progress (fnlp_bench.bench.reproduce): every stage reports on stderr, stdout stays clean.

The stages are replaced by fakes (the real pipeline runs in tests/cli/test_cli.py, marked slow), so
this checks what the driver shows and passes on: generate's progress callback, trainings n/N with
an ETA, Table III's per-NLP lines moved off stdout, the report's file count.
"""

from __future__ import annotations

import importlib
import json

import pytest

from fnlp_bench.bench.reproduce import format_duration, format_eta, reproduce

reproduce_module = importlib.import_module("fnlp_bench.bench.reproduce")  # the package exports the function


@pytest.fixture()
def fakes(monkeypatch):
    """Fake stages; returns the record of what they were called with."""
    seen = {"trained": [], "progress": None}

    def generate(name, splits, out, seed, workers, limit, progress):
        seen["progress"] = progress
        out.mkdir(parents=True, exist_ok=True)
        for done in range(4):
            if progress:
                progress(done, 3)
        (out / "manifest.json").write_text("{}")

    def train(config, data, run, progress, overwrite=False):
        seen["trained"].append((config.model, config.seed))
        run.mkdir(parents=True, exist_ok=True)
        (run / "model.pt").write_bytes(b"")
        (run / "metrics.json").write_text(json.dumps({"data_checksum": "d" * 64}))  # trained on this data
        (run / "config.json").write_text(json.dumps(config.to_dict()))  # with this config

    def run_table3(run, data, splits, n, progress):
        print("[table3] train tiny-000 GNN+g1: 3 solves")  # the real one prints its progress to stdout
        return {}

    for name, fn in {"generate": generate, "train": train, "run_table3": run_table3,
                     "dataset_checksum": lambda d: "d" * 64, "evaluate_run": lambda run, data, write: {},
                     "leaderboard_record": lambda run, data, ev: {}, "write_record": lambda rec, board: None,
                     "write_table3": lambda res, path: None, "model_checksum": lambda run: "m" * 64,
                     "report": lambda board, data: {"table1.md": "t1", "table2.md": "t2"}}.items():
        monkeypatch.setattr(reproduce_module, name, fn)
    return seen


def test_every_stage_reports_progress_on_stderr(tmp_path, fakes, capsys):
    out = reproduce("tiny", root=tmp_path, workers=1)
    cap = capsys.readouterr()
    assert cap.out == ""  # the CLI's JSON is the only thing on stdout
    err = cap.err
    assert callable(fakes["progress"]) and "3/3" in err and "shard" in err  # generate's bar, passed through
    n = len(fakes["trained"])
    assert n == 8  # 4 models (GNN, MLP, MLP-SEQ, rule) x the tiny plan's 2 seeds
    assert "train gnn seed 0 (1/8, ETA unknown)" in err
    assert "train gnn seed 1 (2/8, ETA " in err and "train rule seed 1 (8/8, ETA " in err
    assert "evaluate mlp seed 1" in err and "8 runs trained and evaluated in 0 s" in err
    assert "[table3] train tiny-000 GNN+g1" in err
    assert "report: 2 files in" in err
    assert out["preset"] == "tiny-v2"


def test_trained_runs_are_skipped_and_not_counted(tmp_path, fakes, capsys):
    reproduce("tiny", root=tmp_path, workers=1)
    capsys.readouterr()
    (tmp_path / "runs" / "tiny-v2" / "mlp-seed1" / "model.pt").unlink()
    fakes["trained"].clear()
    reproduce("tiny", root=tmp_path, workers=1)
    err = capsys.readouterr().err
    assert fakes["trained"] == [("mlp", 1)]
    assert "dataset" in err and "complete, skipped" in err
    assert "7 of 8 runs already trained, skipped" in err and "train mlp seed 1 (1/1, ETA unknown)" in err


def test_runs_of_another_config_are_retrained(tmp_path, fakes, capsys):
    """A run trained with settings other than today's defaults (here: a weight average the defaults
    do not use) is trained again; the others are kept."""
    reproduce("tiny", root=tmp_path, workers=1)
    capsys.readouterr()
    cfg_file = tmp_path / "runs" / "tiny-v2" / "gnn-seed0" / "config.json"
    old = json.loads(cfg_file.read_text())
    old["ema"] = 0.5
    cfg_file.write_text(json.dumps(old))
    fakes["trained"].clear()
    reproduce("tiny", root=tmp_path, workers=1)
    assert fakes["trained"] == [("gnn", 0)]
    assert "7 of 8 runs already trained, skipped" in capsys.readouterr().err


def test_a_dataset_versions_defaults_reach_training_and_retrain_older_runs(tmp_path, fakes, monkeypatch, capsys):
    """DATASET_DEFAULTS of the preset's version are part of today's config: runs train with them,
    and a run trained before they were set is retrained."""
    from fnlp_bench.learn import config as learn_config

    seen = []
    real_train = reproduce_module.train

    def train(config, data, run, progress, overwrite=False):
        seen.append((config.model, config.ema))
        real_train(config, data, run, progress, overwrite)

    monkeypatch.setattr(reproduce_module, "train", train)
    reproduce("tiny", root=tmp_path, workers=1)
    assert ("gnn", 0.0) in seen and all(e == 0.0 for _, e in seen)
    monkeypatch.setitem(learn_config.DATASET_DEFAULTS, "tiny-v2", {"gnn": {"ema": 0.5}})
    seen.clear()
    reproduce("tiny", root=tmp_path, workers=1)
    assert seen == [("gnn", 0.5), ("gnn", 0.5)]  # the GNN's two seeds, the other models kept
    capsys.readouterr()


def test_no_progress_keeps_the_stage_lines_only(tmp_path, fakes, capsys):
    reproduce("tiny", root=tmp_path, workers=1, progress=False)
    err = capsys.readouterr().err
    assert fakes["progress"] is None
    assert "[2/4] training" in err and "  train gnn seed 0\n" in err and "ETA" not in err and "shard" not in err


def test_eta_format_and_estimate():
    assert format_eta(None) == "ETA unknown"
    assert format_eta(42.4) == "ETA 42 s"
    assert format_eta(185) == "ETA 3 min 05 s"
    assert format_eta(3720) == "ETA 1 h 02 min"
    assert format_duration(59.6) == "1 min 00 s"
    # per-model means where that model ran, the mean of all runs otherwise
    assert reproduce_module._eta(["gnn", "mlp", "mlp-seq"], {"gnn": [60.0, 40.0], "mlp": [10.0]}) == \
        pytest.approx(50 + 10 + 110 / 3)
    assert reproduce_module._eta(["gnn"], {}) is None


def test_planner_table_is_rerun_when_its_settings_are_not_todays(tmp_path, fakes, monkeypatch, capsys):
    """``--tamp`` reuses a ``tamp.json`` only for the same problems, GNN, budget and planner
    settings; one made with another conflict check (say, the older 10 fresh starts) is run again."""
    from fnlp_bench.plan import planner_options

    ran = []

    def run_tamp(run, problems, methods, time_budget_s, workers, progress):
        ran.append(problems)
        return {"problems": problems, "gnn_model_sha256": "m" * 64, "time_budget_s": time_budget_s,
                "planner_options": planner_options()}

    def write_tamp(res, root, version):
        (root / version).mkdir(parents=True, exist_ok=True)
        (root / version / "tamp.json").write_text(json.dumps(res))

    monkeypatch.setattr(reproduce_module, "run_tamp", run_tamp)
    monkeypatch.setattr(reproduce_module, "write_tamp", write_tamp)
    reproduce("tiny", root=tmp_path, workers=1, tamp=True)
    reproduce("tiny", root=tmp_path, workers=1, tamp=True)
    assert ran == ["tamp-mini-v2"] and "planner table: done, skipped" in capsys.readouterr().err
    tj = tmp_path / "leaderboard" / "tiny-v2" / "tamp.json"
    old = json.loads(tj.read_text())
    old["planner_options"]["verify_restarts"] = 10
    tj.write_text(json.dumps(old))
    reproduce("tiny", root=tmp_path, workers=1, tamp=True)
    assert ran == ["tamp-mini-v2", "tamp-mini-v2"]

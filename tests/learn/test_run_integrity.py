"""Run integrity (fnlp_bench.learn.checkpoint): a run records its dataset's checksum and is scored
only on that dataset unless asked; ``train`` refuses a non-empty folder unless ``overwrite`` (which
clears it); a broken run folder is a UserError naming the file."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import torch

from fnlp_bench.bench.evaluator import evaluate_run
from fnlp_bench.data import dataset_checksum
from fnlp_bench.errors import UserError
from fnlp_bench.learn import TrainConfig, check_run_data, load_model, prepare_run_dir, run_data, train

from test_models import write_synthetic_dataset


def _cfg(model: str = "gnn", **kw) -> TrainConfig:
    return TrainConfig(**{**dict(model=model, hidden=8, rounds=1, layers=1, epochs=1, patience=0, batch_size=4,
                                 seed=1), **kw})


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    a, b = tmp_path_factory.mktemp("data-a"), tmp_path_factory.mktemp("data-b")
    write_synthetic_dataset(a, n_train=8, n_test=2)
    write_synthetic_dataset(b, n_train=6, n_test=2)
    assert dataset_checksum(a) != dataset_checksum(b)
    return a, b


@pytest.fixture(scope="module")
def run(datasets, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "gnn"
    train(_cfg(), datasets[0], out, progress=False)
    return out


def test_run_records_its_dataset(datasets, run):
    rec = run_data(run)
    assert rec == {"data_dir": str(datasets[0]), "data_checksum": dataset_checksum(datasets[0])}
    assert json.loads((run / "metrics.json").read_text())["data_checksum"] == dataset_checksum(datasets[0])


def test_evaluation_on_other_data_is_refused_unless_asked(datasets, run, tmp_path):
    a, b = datasets
    with pytest.raises(UserError, match="trained on dataset .* pass --other-data"):
        evaluate_run(run, b, splits=["actions"])
    ev = evaluate_run(run, a, splits=["actions"], write=True)
    assert (run / "evaluation.dataset").read_text().strip() == dataset_checksum(a)
    other = evaluate_run(run, b, splits=["actions"], write=True, other_data=True)
    assert set(other) == {"actions"} and other["actions"]["n_nlps"] == 2
    side = f"evaluation-{dataset_checksum(b)[:12]}"  # written beside, the run's own evaluation kept
    assert (run / f"{side}.dataset").read_text().strip() == dataset_checksum(b)
    assert json.loads((run / f"{side}.json").read_text()) == other
    assert (run / "evaluation.dataset").read_text().strip() == dataset_checksum(a)
    assert ev["actions"]["n_nlps"] == 2
    assert check_run_data(run, dataset_checksum(a))["same_data"] is True
    assert check_run_data(run, dataset_checksum(b), other_data=True)["same_data"] is False


def test_a_run_without_a_recorded_dataset_is_refused(datasets, run, tmp_path):
    old = tmp_path / "old"
    old.mkdir()
    for f in ("model.pt", "config.json"):
        (old / f).write_bytes((run / f).read_bytes())
    m = json.loads((run / "metrics.json").read_text())
    del m["data_checksum"]
    (old / "metrics.json").write_text(json.dumps(m))
    with pytest.raises(UserError, match="records no training dataset checksum"):
        evaluate_run(old, datasets[0], splits=["actions"])
    (old / "metrics.json").write_text(json.dumps({**m, "data_checksum": 3}))
    with pytest.raises(UserError, match="metrics.json: data_checksum is 3"):
        evaluate_run(old, datasets[0], splits=["actions"])


def test_train_refuses_a_non_empty_out_and_overwrite_clears_it(datasets, run, tmp_path):
    a = datasets[0]
    out = tmp_path / "r"
    train(_cfg(), a, out, progress=False)
    (out / "evaluation.json").write_text("{}")
    (out / "evaluation.dataset").write_text("stale\n")
    (out / "sub").mkdir()
    before = (out / "model.pt").read_bytes()
    with pytest.raises(UserError, match="is not empty.*--overwrite"):
        train(_cfg("mlp"), a, out, progress=False)
    assert (out / "model.pt").read_bytes() == before and json.loads((out / "config.json").read_text())["model"] == "gnn"
    # a bad config is refused before anything is deleted
    with pytest.raises(UserError, match="geometry=relative is implemented for the gnn only"):
        train(_cfg("mlp", geometry="relative"), a, out, progress=False, overwrite=True)
    assert (out / "evaluation.json").exists()
    train(_cfg("mlp"), a, out, progress=False, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "metrics.json", "model.pt"]
    assert json.loads((out / "config.json").read_text())["model"] == "mlp"
    assert load_model(out)[1].model == "mlp"


def test_overwrite_only_clears_run_folders(datasets, tmp_path):
    keep = tmp_path / "notes"
    keep.mkdir()
    (keep / "mine.txt").write_text("do not delete")
    with pytest.raises(UserError, match="not a run folder"):
        train(_cfg(), datasets[0], keep, progress=False, overwrite=True)
    assert (keep / "mine.txt").read_text() == "do not delete"
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(UserError, match="is a file"):
        prepare_run_dir(f, overwrite=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert prepare_run_dir(empty) == empty and prepare_run_dir(tmp_path / "new") == tmp_path / "new"


def _copy_run(run, dst):
    dst.mkdir()
    for p in run.iterdir():
        if p.is_file():
            (dst / p.name).write_bytes(p.read_bytes())
    return dst


@pytest.mark.parametrize("case,match", [
    ("config-not-json", r"config.json: not readable JSON"),
    ("config-not-utf8", r"config.json: not readable JSON"),
    ("config-a-list", r"config.json: holds a JSON list"),
    ("config-wrong-type", r"config.json: field hidden is '8' \(str\)"),
    ("config-bool-for-int", r"config.json: field rounds is True"),
    ("config-nan-lr", r"config.json: field lr is nan"),
    ("config-unknown-field", r"config.json: unknown training option\(s\) hiden"),
    ("config-unknown-model", r"config.json: .*unknown model"),
    ("weights-empty", r"model.pt does not hold the weights"),
    ("weights-garbage", r"model.pt does not hold the weights"),
    ("weights-nan", r"model.pt: non-finite weights in"),
])
def test_a_broken_run_folder_is_a_user_error_naming_the_file(run, tmp_path, case, match):
    bad = _copy_run(run, tmp_path / case)
    cfg = json.loads((bad / "config.json").read_text())
    if case == "config-not-json":
        (bad / "config.json").write_text('{"model": "gnn",')
    elif case == "config-not-utf8":
        (bad / "config.json").write_bytes(b'{"model": "\xff"}')
    elif case == "config-a-list":
        (bad / "config.json").write_text("[1, 2]")
    elif case == "config-wrong-type":
        (bad / "config.json").write_text(json.dumps({**cfg, "hidden": "8"}))
    elif case == "config-bool-for-int":
        (bad / "config.json").write_text(json.dumps({**cfg, "rounds": True}))
    elif case == "config-nan-lr":
        (bad / "config.json").write_text(json.dumps({**cfg, "lr": float("nan")}))
    elif case == "config-unknown-field":
        (bad / "config.json").write_text(json.dumps({**cfg, "hiden": 3}))
    elif case == "config-unknown-model":
        (bad / "config.json").write_text(json.dumps({**cfg, "model": "transformer"}))
    elif case == "weights-empty":
        (bad / "model.pt").write_bytes(b"")
    elif case == "weights-garbage":
        (bad / "model.pt").write_bytes(b"\x00" * 100)
    elif case == "weights-nan":
        state = torch.load(bad / "model.pt", weights_only=True)
        k = next(k for k, v in state.items() if v.is_floating_point())
        state[k] = torch.full_like(state[k], float("nan"))
        torch.save(state, bad / "model.pt")
    with pytest.raises(UserError, match=match) as e:
        load_model(bad)
    assert str(bad) in str(e.value) and "\n" not in str(e.value)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "fnlp_bench.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


def _one_error_line(r, fragment):
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in r.stderr, r.stderr


@pytest.mark.slow  # four CLI processes (torch imports): ~30 s
def test_cli_train_and_evaluate_values_and_refusals(datasets, tmp_path):
    a, b = datasets
    out = tmp_path / "cli-run"
    r = _cli("train", "--model", "mlp", "--data", a, "--out", out, "--epochs", "2", "--hidden", "8", "--no-progress")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["data_checksum"] == dataset_checksum(a) and res["data_dir"] == str(a) and res["model"] == "mlp"
    assert res["epochs_run"] == 2 and 1 <= res["best_epoch"] <= 2 and res["n_train_nlps"] + res["n_val_nlps"] == 8
    assert res["params"] == sum(v.numel() for v in torch.load(out / "model.pt", weights_only=True).values())
    _one_error_line(_cli("train", "--model", "gnn", "--data", a, "--out", out, "--no-progress"), "is not empty")
    assert load_model(out)[1].model == "mlp"
    _one_error_line(_cli("evaluate", "--run", out, "--data", b), "--other-data")
    r = _cli("evaluate", "--run", out, "--data", b, "--other-data")
    assert r.returncode == 0, r.stderr
    ev = json.loads(r.stdout)
    side = f"evaluation-{dataset_checksum(b)[:12]}"
    assert ev["actions"]["n_nlps"] == 2 and (out / f"{side}.dataset").read_text().strip() == dataset_checksum(b)
    assert json.loads((out / f"{side}.json").read_text()) == ev

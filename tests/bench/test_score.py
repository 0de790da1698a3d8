"""Scoring outside predictions (fnlp_bench.bench.score, the dataset-tied Evaluator, outside leaderboard records): the
round trip ``predict`` -> file -> ``score`` == ``evaluate_run`` on a generated tiny dataset, and malformed files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from fnlp_bench.bench import (
    PREDICTIONS_FORMAT, Evaluator, build_tables, default_leaderboard, evaluate_run, leaderboard_record,
    load_predictions, load_records, predict_run, read_predictions, score_predictions, write_predictions,
)
from fnlp_bench.bench.evaluator import validation_ids
from fnlp_bench.cli import app
from fnlp_bench.data import SPLITS, generate, get_preset, sha256_file
from fnlp_bench.errors import UserError
from fnlp_bench.learn import FNLPDataset, TrainConfig, train

SCORED = list(SPLITS) + ["val"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny dataset (seed 0: Train, its test split and +Actions hold infeasible NLPs) and a 2-epoch GNN."""
    root = tmp_path_factory.mktemp("score")
    data, run = root / "data", root / "gnn"
    generate("tiny", list(SPLITS), data, seed=0, workers=1)
    train(TrainConfig(model="gnn", epochs=2, hidden=16, rounds=2, seed=3), data, run, progress=False)
    return data, run


@pytest.fixture(scope="module")
def evaluation(tiny):
    data, run = tiny
    return evaluate_run(run, data, SCORED)


@pytest.fixture(scope="module")
def pred_file(tiny, tmp_path_factory):
    data, run = tiny
    return write_predictions(predict_run(run, data), data, tmp_path_factory.mktemp("pred") / "p.parquet")


def _rows(path):
    r = read_predictions(path)
    return [{"nlp_id": a, "variable": b, "p_feasible": c} for a, b, c in zip(r.nlp_id, r.variable, r.p_feasible)]


def _json(path, rows, fmt=PREDICTIONS_FORMAT):
    path.write_text(json.dumps({"format": fmt, "predictions": rows}))
    return path


@pytest.mark.parametrize("suffix", [".parquet", ".json"])
def test_round_trip_equals_evaluate_run(tiny, evaluation, tmp_path, suffix):
    data, run = tiny
    preds = predict_run(run, data, SCORED)
    path = write_predictions(preds, data, tmp_path / f"ours{suffix}")
    back = load_predictions(path, data, SCORED)
    for s in SCORED:  # each variable's probability comes back to its place, bit for bit
        assert back[s].keys() == preds[s].keys()
        for nid, y in preds[s].items():
            np.testing.assert_array_equal(back[s][nid], y.astype(np.float64))
    scored = score_predictions(data, path, SCORED)
    assert list(scored) == SCORED
    for s in SCORED:
        want = {k: v for k, v in evaluation[s].items() if k != "geometry_reliance"}
        assert scored[s] == want, s  # exactly the same numbers, not approximately
    # honest: the tiny data exercise both classes and Table II somewhere
    assert sum(evaluation[s]["table1"]["n_infeasible"] for s in SPLITS) > 0
    assert sum(evaluation[s]["table2"]["n_true_mis"] for s in SPLITS) > 0, "tiny seed 0 lost its MIS; pick a seed"
    n_vars = sum(evaluation[s]["n_variables"] for s in SPLITS)
    assert len(read_predictions(path).nlp_id) == n_vars  # val's NLPs are train's: written once


def test_perfect_predictions_score_perfectly(tiny, tmp_path):
    """The labels themselves, through a file, score 100 %: a row that lands on the wrong variable would not."""
    data, _ = tiny
    labels = {}
    for s in SPLITS:
        ds = FNLPDataset(data / f"{s}.h5", in_memory=True)
        labels[s] = {ds[k].nlp_id: ds[k].y.numpy() for k in range(len(ds))}
    path = write_predictions(labels, data, tmp_path / "labels.json")
    got = score_predictions(data, path)
    for s in SPLITS:
        t1, t2 = got[s]["table1"], got[s]["table2"]
        assert t1["correct_feasible"] == t1["n_feasible"] and t1["correct_infeasible"] == t1["n_infeasible"]
        assert t2["n_found_mis"] == t2["n_true_mis"] and t2["n_components_no_mis"] == 0
    assert got["actions"]["table1"]["acc_infeasible"] == 1.0 and got["actions"]["table2"]["found_over_total"] == 1.0
    flipped = {s: {k: 1.0 - y for k, y in p.items()} for s, p in labels.items()}
    worst = score_predictions(data, write_predictions(flipped, data, tmp_path / "flipped.json"))
    assert worst["actions"]["table1"]["acc_infeasible"] == 0.0 and worst["actions"]["table1"]["acc_feasible"] == 0.0


def test_cli_predict_score_report(tiny, evaluation, tmp_path, capsys):
    data, run = tiny
    out, board = tmp_path / "mine.json", tmp_path / "lb"
    app(["predict", "--run", str(run), "--data", str(data), "--out", str(out)], standalone_mode=False)
    assert json.loads(capsys.readouterr().out)["out"] == str(out)
    app(["score", "--data", str(data), "--predictions", str(out), "--name", "outside-gnn", "--who", "tests, a GNN",
         "--seed", "2", "--leaderboard", str(board)], standalone_mode=False)
    res = json.loads(capsys.readouterr().out)
    assert res["model"] == "outside-gnn" and sorted(res["splits"]) == sorted(SPLITS)
    for s in SPLITS:
        assert res["splits"][s]["table1"] == evaluation[s]["table1"]
        assert res["splits"][s]["table2"] == evaluation[s]["table2"]
    (rec,) = load_records(board)
    assert rec["model"] == "outside-gnn" and rec["who"] == "tests, a GNN" and rec["seed"] == 2
    assert rec["dataset"]["preset"] == "tiny-v2" and rec["predictions"]["sha256"] == sha256_file(out)
    assert rec["run_dir"] is None and res["record"].endswith(f"outside-gnn-seed2-{rec['dataset']['sha256'][:8]}.json")
    build_tables(board, board)  # the tables of fnlp-bench report (without its slow figures)
    table1 = (board / "table1.md").read_text()
    assert "| outside-gnn | submitted | n=1 |" in table1
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:  # the CLI's top-level handler: one line "error: ...", exit 2
        app(["score", "--data", str(data), "--predictions", str(out), "--name", "gnn", "--no-record"],
            standalone_mode=False)
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith("error: ") and "baselines" in err and err.count("\n") == 1


def test_subset_of_splits_and_val(tiny, evaluation, pred_file):
    data, _ = tiny
    got = score_predictions(data, pred_file, ["val", "actions"])
    assert list(got) == ["val", "actions"]
    assert got["val"]["n_nlps"] == len(validation_ids(data)) == get_preset("tiny").n_val()
    assert got["val"]["table1"] == evaluation["val"]["table1"]
    # a file of the validation part only scores val, not train
    val_ids = set(validation_ids(data))
    rows = [r for r in _rows(pred_file) if r["nlp_id"] in val_ids]
    p = _json(pred_file.parent / "val.json", rows)
    assert score_predictions(data, p, ["val"])["val"]["table2"] == evaluation["val"]["table2"]
    with pytest.raises(UserError, match="no prediction for variable"):
        score_predictions(data, p, ["train"])


@pytest.mark.parametrize("edit, message", [
    (lambda rows: rows[:-1], "no prediction for variable"),
    (lambda rows: rows + [dict(rows[3])], "row {n}: a second prediction for variable .* \\(the first is row 3\\)"),
    (lambda rows: [dict(r, p_feasible=float("nan")) if i == 5 else r for i, r in enumerate(rows)],
     "row 5: p_feasible = nan .*not a probability"),
    (lambda rows: [dict(r, p_feasible=2.5) if i == 7 else r for i, r in enumerate(rows)], "row 7: p_feasible = 2.5"),
    (lambda rows: [dict(r, nlp_id="train-999999") if i == 2 else r for i, r in enumerate(rows)],
     "row 2: nlp_id 'train-999999' is not an NLP of"),
    (lambda rows: [dict(r, variable="q[r9,0]") if i == 4 else r for i, r in enumerate(rows)],
     "row 4: NLP .* has no variable 'q\\[r9,0\\]'"),
    (lambda rows: [dict(r, nlp_id=1) if i == 1 else r for i, r in enumerate(rows)],
     "row 1: nlp_id and variable must be"),
    (lambda rows: [dict(r, p_feasible="0.3") if i == 1 else r for i, r in enumerate(rows)], "row 1: p_feasible must"),
    (lambda rows: [{k: v for k, v in r.items() if k != "variable"} if i == 6 else r for i, r in enumerate(rows)],
     "row 6 has no 'variable'"),
])
def test_malformed_json_rows(tiny, pred_file, tmp_path, edit, message):
    data, _ = tiny
    rows = _rows(pred_file)
    p = _json(tmp_path / "bad.json", edit(rows))
    with pytest.raises(UserError, match=message.replace("{n}", str(len(rows)))) as e:
        load_predictions(p, data)
    assert "\n" not in str(e.value)


def test_malformed_files(tiny, pred_file, tmp_path):
    data, _ = tiny
    rows = _rows(pred_file)
    (tmp_path / "list.json").write_text(json.dumps(rows[:3]))
    with pytest.raises(UserError, match="is a JSON list; wrap the rows"):
        load_predictions(tmp_path / "list.json", data)
    with pytest.raises(UserError, match="format is 'v0'"):
        load_predictions(_json(tmp_path / "v0.json", rows, fmt="v0"), data)
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(UserError, match="not valid JSON"):
        load_predictions(tmp_path / "broken.json", data)
    with pytest.raises(UserError, match=r"ends in .parquet or .json, not '.csv'"):
        load_predictions(tmp_path / "p.csv", data)
    with pytest.raises(UserError, match="not found"):
        load_predictions(tmp_path / "absent.parquet", data)
    t = pq.read_table(pred_file)
    pq.write_table(t.drop(["p_feasible"]), tmp_path / "nocol.parquet")
    with pytest.raises(UserError, match="no column 'p_feasible'"):
        load_predictions(tmp_path / "nocol.parquet", data)
    pq.write_table(t.set_column(2, "p_feasible", pa.array(["x"] * len(t))), tmp_path / "str.parquet")
    with pytest.raises(UserError, match="column 'p_feasible' has type string"):
        load_predictions(tmp_path / "str.parquet", data)
    ps = t["p_feasible"].to_pylist()
    ps[9] = None
    pq.write_table(t.set_column(2, "p_feasible", pa.array(ps, pa.float64())), tmp_path / "null.parquet")
    with pytest.raises(UserError, match="row 9: p_feasible is null"):
        load_predictions(tmp_path / "null.parquet", data)
    # extra columns and any row order are fine (float32 too)
    order = np.random.default_rng(0).permutation(len(t))
    shuffled = t.take(pa.array(order)).append_column("note", pa.array(["x"] * len(t)))
    shuffled = shuffled.set_column(2, "p_feasible", shuffled["p_feasible"].cast(pa.float32()))
    pq.write_table(shuffled, tmp_path / "shuffled.parquet")
    a, b = load_predictions(pred_file, data), load_predictions(tmp_path / "shuffled.parquet", data)
    for s in a:
        for nid in a[s]:
            np.testing.assert_array_equal(a[s][nid].astype(np.float32), b[s][nid])


def test_evaluator_knows_its_dataset(tiny, pred_file):
    data, _ = tiny
    for name in ("quick", "quick-v7"):
        ev = Evaluator(name)
        assert ev.dataset == "quick-v7" and ev.splits == {"train": 480, "test": 128, "blocks": 128, "robots": 128,
                                                          "actions": 64}
        assert "quick-v7" in ev.expected_input_format and PREDICTIONS_FORMAT in ev.expected_input_format
        assert "p_feasible" in ev.expected_input_format and "FEASIBLE" in ev.expected_input_format
        assert "acc_infeasible" in ev.expected_output_format and "found_over_total" in ev.expected_output_format
    assert Evaluator(threshold=0.25).threshold == 0.25 and Evaluator().dataset is None
    with pytest.raises(UserError, match="threshold=0.3"):
        Evaluator(0.3)
    with pytest.raises(UserError, match="unknown preset 'quik'; did you mean 'quick'"):
        Evaluator("quik")
    preds = load_predictions(pred_file, data, ["blocks"])["blocks"]
    with pytest.raises(UserError, match="holds dataset 'tiny-v2', this Evaluator scores 'quick-v7'"):
        Evaluator("quick").evaluate_split(data, "blocks", preds)
    assert Evaluator("tiny").evaluate_split(data, "blocks", preds) == Evaluator().evaluate_split(data, "blocks", preds)


def test_evaluate_split_val_and_unknown_split(tiny, evaluation, pred_file):
    data, _ = tiny
    train = load_predictions(pred_file, data, ["train"])["train"]
    got = Evaluator().evaluate_split(data, "val", train)
    assert got["split"] == "val" and got["table1"] == evaluation["val"]["table1"]
    with pytest.raises(UserError, match="no split 'held-out'; its splits: actions, blocks, robots, test, train "
                                        ".*'val', the validation part of 'train'"):
        Evaluator().evaluate_split(data, "held-out", train)


def test_outside_record_needs_a_name(tiny, evaluation, tmp_path):
    data, _ = tiny
    outside = tmp_path / "their-run"
    outside.mkdir()
    (outside / "weights.bin").write_bytes(b"0")
    with pytest.raises(UserError, match="no model name .* pass model='NAME'"):
        leaderboard_record(outside, data, evaluation)
    with pytest.raises(UserError, match="no model name"):
        leaderboard_record(None, data, evaluation)
    with pytest.raises(UserError, match="cannot name a leaderboard record"):
        leaderboard_record(None, data, evaluation, model="my model/1")
    rec = leaderboard_record(outside, data, evaluation, model="theirs", who="them", seed=4)
    assert (rec["model"], rec["who"], rec["seed"], rec["config"]) == ("theirs", "them", 4, {})
    assert rec["splits"]["actions"]["table1"] == evaluation["actions"]["table1"]


def test_default_leaderboard_folder(tiny, tmp_path):
    data, _ = tiny
    assert default_leaderboard(data) == Path("leaderboard") / "tiny-v2"  # folder "data": the preset's name
    (tmp_path / "tiny-v2-first3").symlink_to(data, target_is_directory=True)
    assert default_leaderboard(tmp_path / "tiny-v2-first3") == Path("leaderboard") / "tiny-v2-first3"

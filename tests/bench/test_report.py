"""Leaderboard records, mean ± std tables, figures and the report (fnlp_bench.bench.leaderboard, tables, figures,
report; synthetic inputs only)."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

from fnlp_bench.bench import (
    PAPER_TABLE1, PAPER_TABLE3, aggregate, build_tables, draw_nlp, leaderboard_record, load_records, plot_accuracy,
    report, write_record,
)
from fnlp_bench.data import dataset_checksum
from toy_nlp import toy_record, write_fake_dataset

PNG = b"\x89PNG\r\n\x1a\n"


def _fake_run(d, model, seed):
    d.mkdir(parents=True, exist_ok=True)
    (d / "config.json").write_text(json.dumps({"model": model, "seed": seed, "hidden": 8}))
    (d / "metrics.json").write_text(json.dumps({"params": 1234, "train_time_s": 5.5, "epochs_run": 3,
                                                "best_epoch": 2, "model": model}))
    return d


def _evaluation(af, ai, fo, mf):
    return {s: {"n_nlps": 4, "split": s,
                "table1": {"acc_feasible": af + k / 100, "acc_infeasible": ai, "n_feasible": 10},
                "table2": {"found_over_total": fo, "minimal_over_found": mf, "n_true_mis": 3}}
            for k, s in enumerate(("train", "blocks"))}


@pytest.fixture()
def board(tmp_path):
    data = write_fake_dataset(tmp_path / "data", {"train": 4, "blocks": 2})
    lb = tmp_path / "lb"
    vals = {("gnn", 0): (0.90, 0.80, 0.5, 0.25), ("gnn", 1): (0.94, 0.70, 0.7, 0.75),
            ("mlp", 0): (0.60, 0.50, 0.1, None)}
    paths = []
    for (model, seed), v in vals.items():
        rec = leaderboard_record(_fake_run(tmp_path / f"{model}{seed}", model, seed), data, _evaluation(*v))
        paths.append(write_record(rec, lb))
    return lb, data, paths


def test_record_fields_and_name(board):
    lb, data, paths = board
    sha = dataset_checksum(data)
    assert paths[0].name == f"gnn-seed0-{sha[:8]}.json" and paths[0].parent == lb / "runs"
    rec = json.loads(paths[0].read_text())
    assert rec["model"] == "gnn" and rec["seed"] == 0 and rec["params"] == 1234 and rec["train_time_s"] == 5.5
    assert rec["dataset"]["sha256"] == sha and rec["dataset"]["preset"] == "fake-v1" and rec["dataset"]["seed"] == 3
    assert rec["dataset"]["version"] == "0.1.0"
    assert rec["config"]["hidden"] == 8
    assert rec["splits"]["train"]["table1"]["acc_feasible"] == pytest.approx(0.90)
    assert rec["splits"]["blocks"]["table2"]["found_over_total"] == pytest.approx(0.5)
    assert len(load_records(lb)) == 3


def test_rewriting_an_unchanged_record_keeps_the_file(board):
    """A rerun that changes nothing but the time leaves the record file alone; a changed record is
    written."""
    lb, data, paths = board
    before = paths[0].read_bytes()
    rec = json.loads(before)
    rec["created"] = "2100-01-01T00:00:00+00:00"
    assert write_record(rec, lb) == paths[0] and paths[0].read_bytes() == before
    rec["params"] = 99
    write_record(rec, lb)
    assert json.loads(paths[0].read_text())["params"] == 99


def test_mean_std_ddof1(board):
    lb, _, _ = board
    rows = {(r["model"], r["split"], r["metric"]): r for r in aggregate(load_records(lb))}
    r = rows[("gnn", "train", "acc_feasible")]
    assert r["n"] == 2 and r["seeds"] == [0, 1]
    assert r["mean"] == pytest.approx(0.92)
    assert r["std"] == pytest.approx(np.std([0.90, 0.94], ddof=1)) == pytest.approx(0.0282842712)
    assert rows[("gnn", "blocks", "minimal_over_found")]["std"] == pytest.approx(np.sqrt(0.125))
    single = rows[("mlp", "train", "acc_infeasible")]
    assert single["n"] == 1 and single["std"] is None and single["mean"] == pytest.approx(0.5)
    assert rows[("mlp", "train", "minimal_over_found")]["n"] == 0  # None values are left out


def test_tables_written(board, tmp_path):
    lb, _, _ = board
    out = tmp_path / "out"
    paths = build_tables(lb, out)
    assert set(paths) == {"table1.md", "table1.csv", "table1.json", "table2.md", "table2.csv", "table2.json"}
    md = (out / "table1.md").read_text()
    assert "92.0 ± 2.8" in md and "n=2" in md and "n=1" in md
    assert "| Train (fit data) |" in md  # no held-out test split: train is the data the models were fitted on
    assert "(94.7, 95.4)" in md  # the paper's GNN Train pair beside ours
    assert "| MLP | ours | n=1 | (60.0, 50.0)" in md
    with open(out / "table1.csv") as fh:
        rows = list(csv.DictReader(fh))
    g = [r for r in rows if (r["model"], r["split"], r["metric"]) == ("gnn", "train", "acc_feasible")][0]
    assert float(g["mean"]) == pytest.approx(0.92) and float(g["std"]) == pytest.approx(0.0282842712)
    assert g["n"] == "2" and float(g["paper"]) == pytest.approx(0.947)
    js = json.loads((out / "table1.json").read_text())  # the same aggregated rows, with the paper's value
    j = [r for r in js["rows"] if (r["model"], r["split"], r["metric"]) == ("gnn", "train", "acc_feasible")][0]
    assert js["table"] == "table1" and j["mean"] == pytest.approx(0.92) and j["n"] == 2
    assert j["paper"] == pytest.approx(0.947) and j["seeds"] == [0, 1]
    assert "(71.2, 54.1)" in (out / "table2.md").read_text()
    assert "table3.md" not in paths


def test_table3_from_json(board):
    lb, _, _ = board
    t3 = {"methods": ["GNN+g1", "Oracle"], "gnn_run_dir": "r", "data_dir": "d", "seed": 0,
          "table3": {"train": {"GNN+g1": [1.0, 1.0], "Oracle": [0.5, 0.25]}},
          "splits": {"train": {"n": 2, "methods": {"GNN+g1": {"calls": 10, "time_s": 2.0},
                                                   "Oracle": {"calls": 5, "time_s": 0.5}}}}}
    (lb / "table3.json").write_text(json.dumps(t3))
    paths = build_tables(lb)
    md = (lb / "table3.md").read_text()
    assert paths["table3.md"] == str(lb / "table3.md")
    assert "(0.50, 0.25)" in md and "(0.83, 0.97)" in md
    with open(lb / "table3.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["method"], float(r["solved_norm"])) for r in rows] == [("GNN+g1", 1.0), ("Oracle", 0.5)]


def test_accuracy_figure_and_report_without_data(board):
    lb, data, _ = board
    p = plot_accuracy(load_records(lb), lb / "figures" / "acc.png")
    assert p.read_bytes()[:8] == PNG
    shutil.rmtree(data)  # the records' data_dir is gone: the figures needing NLPs are skipped
    paths = report(lb, data_dir=None)
    assert (lb / "figures" / "accuracy.png").read_bytes()[:8] == PNG
    assert {"table1.md", "table2.csv", "accuracy.png"} <= set(paths)
    assert not any(k.startswith(("scene_", "fig4_", "fnlp_graph")) for k in paths)


def test_draw_nlp(tmp_path):
    rec = toy_record(["pick r0 b0"])
    y_pred = np.array([0.9, 0.8, 0.1, 0.2, 0.7, 0.3])
    p = draw_nlp(rec, tmp_path / "g.png", y_pred)
    assert p.read_bytes()[:8] == PNG
    assert draw_nlp(rec, tmp_path / "g2.png").read_bytes()[:8] == PNG  # without predictions


def test_dataset_name_marks_a_limited_prefix():
    from fnlp_bench.bench.leaderboard import _dataset_name

    assert _dataset_name({"preset": "paper-v1"}) == "paper-v1"
    assert _dataset_name({"preset": "paper-v1", "partial": {"train": {"nlps": 1200, "of": 4800}}}) == \
        "paper-v1 (prefix: train 1200 of 4800)"


def test_the_paper_numbers_live_in_one_place():
    import fnlp_bench.bench.table3 as table3
    from fnlp_bench.bench import paper

    assert PAPER_TABLE1 is paper.PAPER_TABLE1 and PAPER_TABLE3 is paper.PAPER_TABLE3
    assert not hasattr(table3, "PAPER_TABLE1") and table3.PAPER_TABLE3 is paper.PAPER_TABLE3  # imported, not copied
    assert PAPER_TABLE3["Oracle"]["train"] == (0.83, 0.97) and PAPER_TABLE1["gnn"]["train"] == (94.7, 95.4)

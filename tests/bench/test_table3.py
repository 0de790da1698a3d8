"""Table III (fnlp_bench.bench.table3) and the dataset-backed parts of the report (figures, scene renders) on a
generated tiny dataset."""

from __future__ import annotations

import json

import pytest

from fnlp_bench.bench import evaluate_run, leaderboard_record, report, run_table3, write_record, write_table3
from fnlp_bench.data import generate, iter_records
from fnlp_bench.learn import TrainConfig, train

PNG = b"\x89PNG\r\n\x1a\n"


def _infeasible_split(data, split):
    return any(not r["feasible"] and len(r["mis"]) for r in iter_records(data, split))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny dataset with at least one labelled infeasible NLP, and a 2-epoch GNN on its train split.

    The tiny preset's verdicts move with the generator's code, so a few seeds of the (fast,
    small-NLP) train split are tried first (seed 4 held two small infeasible NLPs when this was
    written), then the other splits of seed 0.
    """
    root = tmp_path_factory.mktemp("t3")
    tries = [(seed, "train") for seed in (4, 1, 0, 5, 2)] + [(0, s) for s in ("actions", "blocks", "robots")]
    for seed, split in tries:
        data = root / f"data{seed}"
        generate("tiny", [split], data, seed=seed, workers=1)
        if _infeasible_split(data, split):
            run = root / f"gnn{seed}"
            if not (data / "train.h5").is_file():
                generate("tiny", ["train"], data, seed=seed, workers=1)
            train(TrainConfig(model="gnn", epochs=2), data, run, progress=False)
            return data, run, split
    pytest.fail("no infeasible NLP found in the tiny preset (seeds 4, 1, 0, 5, 2 of train, seed 0 of the "
                "other splits): Table III has nothing to score; find a seed that has one and put it first")


@pytest.fixture(scope="module")
def t3(tiny):
    data, run, split = tiny
    return run_table3(run, data, [split], n_per_split=1, seed=0, restarts=1)


def test_table3_normalised_by_gnn_g1(t3):
    assert t3["methods"] == ["GNN+g1", "GNN+g1 (paper)", "GNN+e", "Oracle", "Expert", "General 1", "General 2"]
    (split,) = [s for s in t3["table3"] if s != "all"]
    assert t3["splits"][split]["n"] == 1
    raw = t3["splits"][split]["methods"]
    base = raw["GNN+g1"]
    assert base["calls"] > 0 and base["time_s"] > 0  # the normaliser: its own entry is 1 by construction
    assert set(t3["table3"][split]) == set(t3["methods"])
    for m in t3["methods"]:  # every entry is the method's raw cost over GNN+g1's
        s, t = t3["table3"][split][m]
        assert s == pytest.approx(raw[m]["calls"] / base["calls"]), m
        assert t == pytest.approx(raw[m]["time_s"] / base["time_s"]), m
    # the raw costs are those of the per-NLP rows (one NLP here)
    for r in t3["per_nlp"]:
        assert raw[r["method"]]["calls"] == pytest.approx(r["calls"]), r["method"]


def test_table3_per_nlp_values(t3):
    rows = t3["per_nlp"]
    assert [r["method"] for r in rows] == t3["methods"]
    for r in rows:
        assert r["calls"] == r["calls_feasible"] + r["calls_infeasible"] + r["relaxed_calls"] > 0
        assert r["wall_time_s"] > 0 and r["conflict"] and r["size"] == len(r["conflict"])
    oracle = next(r for r in rows if r["method"] == "Oracle")
    # the Oracle keeps a stored (certified) MIS: it passes the post-hoc check and is not refuted
    assert oracle["certified"] and not oracle["refuted"]
    pooled = t3["splits"]["all"]["methods"]
    assert pooled["Oracle"]["n_certified"] == 1 and pooled["Oracle"]["n_refuted"] == 0
    assert oracle["is_stored_mis"]  # started on a stored MIS: Solve + Reduce keeps it
    # 1 solve of the MIS + one per deletion (fresh cache) + the guard's warm-started re-solves
    from fnlp_bench.conflicts import GUARD_CHECKS

    assert oracle["repairs"] == 0
    assert oracle["calls"] == 1 + oracle["size"] + min(GUARD_CHECKS, oracle["size"])


def test_table3_unknown_method(tiny):
    with pytest.raises(ValueError, match="unknown Table III method"):
        run_table3(tiny[1], tiny[0], [tiny[2]], 1, methods=["GNN+x"])


def test_report_with_dataset(tiny, t3, tmp_path):
    data, run, split = tiny
    lb = tmp_path / "lb"
    write_record(leaderboard_record(run, data, evaluate_run(run, data, ["train"])), lb)
    write_table3(t3, lb / "table3.json")
    paths = report(lb, data)
    for k in ("table1.md", "table2.md", "table3.md", "table3.csv"):
        assert k in paths
    for k in ("accuracy.png", "scene_train.png", "fig4_scenes.png", "fnlp_graph.png"):
        assert open(paths[k], "rb").read(8) == PNG, k
    assert "(1.00, 1.00)" in (lb / "table3.md").read_text()
    rec = json.loads(next((lb / "runs").glob("gnn-seed0-*.json")).read_text())
    assert rec["dataset"]["preset"] == "tiny-v2" and rec["params"] > 0

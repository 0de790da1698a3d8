"""Tests for fnlp_bench.learn.train (loop, determinism, checkpoints) and fnlp_bench.bench.evaluator (metrics)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from fnlp_bench.bench.evaluator import Evaluator, evaluate_run, geometry_reliance, predict, predicted_components
from fnlp_bench.bench.speed import bench_infer
from fnlp_bench.errors import UserError
from fnlp_bench.learn import (
    SUBTYPE_EDGE_ARITY, TrainConfig, default_augment, default_config, default_geometry, load_model, load_source,
    restrict_sub_nlps, split_train_val, train, weighted_bce,
)
from fnlp_bench.learn.registry import build_model
from fnlp_bench.learn.train import _evaluate
from fnlp_bench.nlp import VARIABLE_CLASSES

from test_models import write_synthetic_dataset


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("synth")
    recs = write_synthetic_dataset(d, n_train=12, n_test=4, val_fraction=0.25)
    return d, recs


def _fast(model: str, **kw) -> TrainConfig:
    base = dict(model=model, hidden=16, rounds=2, layers=2, epochs=6, patience=0, batch_size=4, lr=3e-3, seed=7)
    base.update(kw)
    return TrainConfig(**base)


def _strip(history):
    return [{k: v for k, v in h.items() if k != "time_s"} for h in history]


# ----------------------------------------------------------------------------------------------
# Config, split, loss
# ----------------------------------------------------------------------------------------------
def test_config_round_trip_and_unknown_keys():
    c = TrainConfig(model="mlp", hidden=8)
    assert TrainConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    with pytest.raises(UserError, match="hiden"):
        TrainConfig.from_dict({"hiden": 3})


def test_split_train_val_takes_last_indices(data):
    d, recs = data
    src = load_source(TrainConfig(), d, "train")
    tr, va = split_train_val(src, d)
    assert len(va) == 3 and len(tr) == 9  # round(0.25 * 12)
    assert sorted(src.indices[i] for i in va) == [9, 10, 11]
    assert sorted(tr + va) == list(range(12))


def test_weighted_bce():
    logits = torch.tensor([0.0, 2.0, -1.0])
    y = torch.tensor([1.0, 0.0, 0.0])
    raw = torch.nn.functional.binary_cross_entropy_with_logits(logits, y, reduction="none")
    torch.testing.assert_close(weighted_bce(logits, y, 3.0), (raw[0] + 3 * raw[1] + 3 * raw[2]) / 7)
    torch.testing.assert_close(weighted_bce(logits, y, 1.0), raw.mean())


# ----------------------------------------------------------------------------------------------
# Training loop
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["gnn", "mlp", "mlp-seq"])
def test_training_reduces_loss(data, tmp_path, model):
    d, _ = data
    r = train(_fast(model, epochs=10), d, tmp_path / model, progress=False)
    losses = [h["train_loss"] for h in r["history"]]
    assert len(losses) == 10
    assert losses[-1] < losses[0]
    assert r["params"] > 0 and r["train_time_s"] > 0 and r["n_val_nlps"] == 3 and r["n_train_nlps"] == 9
    n = r["n_train_variables"]
    assert r["infeasible_weight"] == pytest.approx(n["feasible"] / n["infeasible"])
    for f in ("model.pt", "config.json", "metrics.json"):
        assert (tmp_path / model / f).is_file()
    h = r["history"][0]
    assert set(h) >= {"epoch", "train_loss", "val_loss", "val_acc_feasible", "val_acc_infeasible"}


def test_training_is_deterministic(data, tmp_path):
    d, _ = data
    a = train(_fast("gnn"), d, tmp_path / "a", progress=False)
    b = train(_fast("gnn"), d, tmp_path / "b", progress=False)
    assert _strip(a["history"]) == _strip(b["history"])
    sa = torch.load(tmp_path / "a" / "model.pt", weights_only=True)
    sb = torch.load(tmp_path / "b" / "model.pt", weights_only=True)
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    c = train(_fast("gnn", seed=8), d, tmp_path / "c", progress=False)
    assert _strip(c["history"]) != _strip(a["history"])


def test_early_stopping_keeps_best_epoch(data, tmp_path):
    d, _ = data
    r = train(_fast("mlp", epochs=30, patience=2, lr=3e-2), d, tmp_path / "es", progress=False)
    h = r["history"]
    assert len(h) == r["epochs_run"] < 30  # stopped early: patience 2 after the best epoch
    assert r["epochs_run"] - r["best_epoch"] == 2
    keys = [(e["val_balanced_acc"], -e["val_loss"]) for e in h]
    assert keys.index(max(keys)) + 1 == r["best_epoch"]
    assert r["best"]["balanced_acc"] == h[r["best_epoch"] - 1]["val_balanced_acc"]
    # the saved weights are the best epoch's, not the last one's
    m, cfg = load_model(tmp_path / "es")
    src = load_source(cfg, d, "train")
    _, va = split_train_val(src, d)
    again = _evaluate(m, src, va, cfg, r["infeasible_weight"])
    assert again["balanced_acc"] == r["best"]["balanced_acc"]
    assert again["loss"] == pytest.approx(r["best"]["loss"], rel=1e-5)


@pytest.mark.parametrize("model", ["gnn", "mlp"])
def test_weight_average_is_what_is_validated_and_saved(data, tmp_path, model):
    """With ``ema`` the saved weights are the moving average's at the best epoch: the reloaded model
    gives the validation metrics train() reported, and they differ from a run without it (same
    seed, same steps)."""
    d, _ = data
    r = train(_fast(model, ema=0.9), d, tmp_path / "ema", progress=False)
    plain = train(_fast(model), d, tmp_path / "plain", progress=False)
    assert [h["train_loss"] for h in r["history"]] == [h["train_loss"] for h in plain["history"]]  # same steps
    assert _strip(r["history"]) != _strip(plain["history"])  # validated on other weights
    m, cfg = load_model(tmp_path / "ema")
    assert cfg.ema == 0.9
    src = load_source(cfg, d, "train")
    _, va = split_train_val(src, d)
    again = _evaluate(m, src, va, cfg, r["infeasible_weight"])
    assert again["loss"] == pytest.approx(r["best"]["loss"], rel=1e-5)
    with pytest.raises(UserError, match="ema"):
        _fast(model, ema=1.0)


@pytest.mark.parametrize("model", ["gnn", "mlp-seq"])
def test_checkpoint_round_trip(data, tmp_path, model):
    d, _ = data
    run = tmp_path / model
    train(_fast(model, epochs=2), d, run, progress=False)
    state = torch.load(run / "model.pt", weights_only=True)
    assert isinstance(state, dict) and all(isinstance(v, torch.Tensor) for v in state.values())
    m, cfg = load_model(run)
    assert cfg == dataclasses.replace(_fast(model, epochs=2), device="cpu")
    p1 = predict(m, cfg, d, "actions")
    assert p1 and all(((p1[k] >= 0) & (p1[k] <= 1)).all() for k in p1)
    # the reloaded model is the trained one: its validation metrics are those train() reported
    r = json.loads((run / "metrics.json").read_text())
    src = load_source(cfg, d, "train")
    _, va = split_train_val(src, d)
    again = _evaluate(m, src, va, cfg, r["infeasible_weight"])
    assert again["balanced_acc"] == r["best"]["balanced_acc"]
    assert again["loss"] == pytest.approx(r["best"]["loss"], rel=1e-5)
    # and not an untrained one (same config, fresh weights): some prediction differs
    fresh = predict(build_model(cfg.model, cfg).eval(), cfg, d, "actions")
    assert any(not np.allclose(p1[k], fresh[k]) for k in p1)


def test_load_model_errors(tmp_path):
    with pytest.raises(UserError, match="not a training run"):
        load_model(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps(TrainConfig(hidden=8).to_dict()))
    torch.save({"nope": torch.zeros(1)}, tmp_path / "model.pt")
    with pytest.raises(UserError, match="retrain"):
        load_model(tmp_path)


def test_unknown_model_name(data, tmp_path):
    with pytest.raises(UserError, match="did you mean 'mlp-seq'"):
        train(TrainConfig(model="mlp-sq"), data[0], tmp_path)


def test_evaluate_run(data, tmp_path):
    d, recs = data
    run = tmp_path / "run"
    train(_fast("gnn", epochs=3), d, run, progress=False)
    res = evaluate_run(run, d, write=True)
    assert set(res) == {"train", "actions"}
    assert res["actions"]["n_nlps"] == 4 and res["train"]["n_nlps"] == 12
    t1 = res["train"]["table1"]
    assert t1["n_feasible"] + t1["n_infeasible"] == sum(len(r["y"]) for r in recs["train"])
    assert res["train"]["table2"]["n_true_mis"] == sum(len(r["mis"]) for r in recs["train"])
    assert json.loads((run / "evaluation.json").read_text()) == json.loads(json.dumps(res))
    val = evaluate_run(run, d, ["val"])["val"]
    assert val["n_nlps"] == 3


def test_geometry_reliance_is_zero_for_a_geometry_blind_gnn(data, tmp_path):
    """evaluate_run's geometry probe: exact on hand-made predictions; > 0 for a trained GNN; exactly 0
    once the encoder's weights on the geometry columns of z^0 are zeroed (the model cannot see them)."""
    g = geometry_reliance({"a": np.array([0.9, 0.4]), "b": np.array([0.2])},
                          {"a": np.array([0.7, 0.6]), "b": np.array([0.2])})
    assert g["mean_abs_change"] == pytest.approx(0.4 / 3) and g["flipped_share"] == pytest.approx(1 / 3)
    d, _ = data
    run = tmp_path / "run"
    train(_fast("gnn", epochs=3), d, run, progress=False)
    seen = evaluate_run(run, d, ["actions"])["actions"]["geometry_reliance"]
    assert seen["mean_abs_change"] > 1e-4
    blind = tmp_path / "blind"
    shutil.copytree(run, blind)
    state = torch.load(blind / "model.pt", weights_only=True)
    state["encoder.0.weight"][:, len(VARIABLE_CLASSES):] = 0
    torch.save(state, blind / "model.pt")
    g = evaluate_run(blind, d, ["actions"])["actions"]["geometry_reliance"]
    assert g == {"mean_abs_change": 0.0, "flipped_share": 0.0}
    mlp = tmp_path / "mlp"
    train(_fast("mlp", epochs=1), d, mlp, progress=False)
    assert "geometry_reliance" not in evaluate_run(mlp, d, ["actions"])["actions"]


# ----------------------------------------------------------------------------------------------
# Evaluator on hand-made predictions
# ----------------------------------------------------------------------------------------------
def test_predicted_components_are_variable_induced():
    edges = {"Equal": np.array([[0, 1], [3, 4]]), "Kin": np.array([[1, 2, 5, -1]])}
    y_pred = np.array([0.1, 0.2, 0.3, 0.4, 0.9, 0.6])  # 4 and 5 feasible
    comps = predicted_components(y_pred, edges)
    # Kin(1,2,5) is not in the induced subgraph (5 not a candidate): 2 is alone; 3 alone (4 feasible)
    assert comps == [frozenset({0, 1}), frozenset({2}), frozenset({3})]
    y_pred[5] = 0.2
    assert predicted_components(y_pred, edges) == [frozenset({0, 1, 2, 5}), frozenset({3})]
    assert predicted_components(y_pred, [[0, 1], [3, 4]], threshold=0.5)[0] == frozenset({0, 1})
    assert predicted_components(np.array([0.5, 0.5]), [[0, 1]]) == []  # 0.5 counts as feasible
    with pytest.raises(ValueError, match="out of range"):
        predicted_components(np.array([0.1, 0.1]), edges)


def test_evaluator_known_answers():
    ev = Evaluator()
    assert "FEASIBLE" in ev.expected_input_format and "FEASIBLE" in Evaluator.__doc__.upper()
    # NLP 1: chain 0-1-2-3-4-5 (Equal), MIS {0,1} and {4,5}
    e1 = {"Equal": np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]])}
    y1 = np.array([0, 0, 1, 1, 0, 0])
    p1 = np.array([0.1, 0.2, 0.4, 0.9, 0.3, 0.8])  # candidates {0,1,2} and {4}
    # NLP 2: feasible, one false alarm {1}
    e2 = {"Collision": np.array([[0, 1]])}
    y2 = np.array([1, 1, 1])
    p2 = np.array([0.7, 0.2, 0.6])
    # NLP 3: MIS {1,2} predicted exactly; MIS {0} found inside nothing
    e3 = {"Kin": np.array([[1, 2, -1, -1]])}
    y3 = np.array([0, 0, 0])
    p3 = np.array([0.6, 0.1, 0.1])
    res = ev.evaluate([
        {"y": y1, "y_pred": p1, "edges": e1, "mis": [[0, 1], [4, 5]]},
        {"y": y2, "y_pred": p2, "edges": e2, "mis": []},
        {"y": y3, "y_pred": p3, "edges": e3, "mis": [[1, 2], [0]], "complete": False},
    ])
    t1, t2 = res["table1"], res["table2"]
    # feasible vars: NLP1 {2: wrong, 3: right}, NLP2 {0 right, 1 wrong, 2 right} -> 3/5
    assert (t1["n_feasible"], t1["correct_feasible"]) == (5, 3) and t1["acc_feasible"] == pytest.approx(0.6)
    # infeasible vars: NLP1 {0,1,4 right, 5 wrong}, NLP3 {1,2 right, 0 wrong} -> 5/7
    assert (t1["n_infeasible"], t1["correct_infeasible"]) == (7, 5)
    assert t1["acc_infeasible"] == pytest.approx(5 / 7)
    # components: NLP1 {0,1,2} (contains MIS {0,1}), {4}; NLP2 {1}; NLP3 {1,2} (= MIS)
    assert t2["n_components"] == 4 and t2["n_true_mis"] == 4
    assert t2["n_found_mis"] == 2 and t2["found_over_total"] == pytest.approx(0.5)
    assert t2["n_found_components"] == 2 and t2["n_minimal_components"] == 1
    assert t2["minimal_over_found"] == pytest.approx(0.5)
    assert t2["n_components_no_mis"] == 2 and t2["no_mis_share"] == pytest.approx(0.5)
    # NLP3's labelling is incomplete: only NLP1/2 components enter the "complete" share ({4}, {1} of 3)
    assert t2["n_components_complete"] == 3 and t2["no_mis_share_complete_labelling"] == pytest.approx(2 / 3)
    assert res["n_nlps"] == 3 and res["n_variables"] == 12


def test_evaluator_rejects_bad_input():
    ev = Evaluator()
    with pytest.raises(ValueError, match="shape"):
        ev.evaluate([{"y": np.ones(3), "y_pred": np.ones(2), "edges": {}, "mis": []}])
    with pytest.raises(ValueError, match="logits"):
        ev.evaluate([{"y": np.ones(2), "y_pred": np.array([3.0, -1.0]), "edges": {}, "mis": []}])
    empty = ev.evaluate([])
    assert empty["table1"]["acc_feasible"] is None and empty["table2"]["found_over_total"] is None


def test_evaluate_split_needs_every_prediction(data):
    d, recs = data
    ev = Evaluator()
    perfect = {r["nlp_id"]: r["y"].astype(float) for r in recs["actions"]}
    res = ev.evaluate_split(d, "actions", perfect)
    assert res["table1"]["acc_feasible"] == 1.0
    if res["table1"]["n_infeasible"]:
        assert res["table1"]["acc_infeasible"] == 1.0
    with pytest.raises(UserError, match="no prediction"):
        ev.evaluate_split(d, "actions", dict(list(perfect.items())[:1]))


def test_se2_augmentation_is_seeded_changes_training_and_is_gnn_only(data, tmp_path):
    d, _ = data
    a = train(_fast("gnn", augment="se2"), d, tmp_path / "a", progress=False)
    b = train(_fast("gnn", augment="se2"), d, tmp_path / "b", progress=False)
    plain = train(_fast("gnn"), d, tmp_path / "p", progress=False)
    assert _strip(a["history"]) == _strip(b["history"])  # deterministic under the seed
    assert [h["train_loss"] for h in a["history"]] != [h["train_loss"] for h in plain["history"]]
    assert json.loads((tmp_path / "a" / "config.json").read_text())["augment"] == "se2"
    with pytest.raises(UserError, match="gnn only"):
        train(_fast("mlp", augment="se2"), d, tmp_path / "m", progress=False)
    with pytest.raises(UserError, match="unknown augmentation"):
        train(_fast("gnn", augment="mirror"), d, tmp_path / "x", progress=False)


@pytest.mark.parametrize("augment", ["half-turn", "idle-robot", "sub-nlp"])
def test_augmentations_are_seeded_and_gnn_only(data, tmp_path, augment):
    d, _ = data
    assert (default_augment("gnn"), default_augment("mlp"), default_augment("mlp-seq")) == ("idle-robot", "none", "none")
    a = train(_fast("gnn", augment=augment), d, tmp_path / "a", progress=False)
    b = train(_fast("gnn", augment=augment), d, tmp_path / "b", progress=False)
    plain = train(_fast("gnn"), d, tmp_path / "p", progress=False)
    assert _strip(a["history"]) == _strip(b["history"])
    assert [h["train_loss"] for h in a["history"]] != [h["train_loss"] for h in plain["history"]]
    assert json.loads((tmp_path / "a" / "config.json").read_text())["augment"] == augment
    if augment == "sub-nlp":  # training attached the sub-NLP information: the batches can be cut
        src = load_source(_fast("gnn", augment=augment), d, "train")
        assert src.sub is not None and any(i.exact for i in src.sub)
        full = src.batch(list(range(len(src))))
        cut = restrict_sub_nlps(full, torch.Generator().manual_seed(0), p=1.0)
        assert cut.x.shape[0] < full.x.shape[0] and cut.n_graphs == full.n_graphs
    with pytest.raises(UserError, match="gnn only"):
        train(_fast("mlp-seq", augment=augment), d, tmp_path / "m", progress=False)


@pytest.mark.parametrize("model", ["gnn", "mlp", "mlp-seq"])
def test_baselines_json_is_the_default_config(model):
    """baselines/<model>.json documents what `fnlp-bench train --model M` runs: keep it true."""
    doc = json.loads((Path(__file__).resolve().parents[2] / "baselines" / f"{model}.json").read_text())
    assert doc == default_config(model).to_dict()
    assert (doc["augment"], doc["geometry"]) == (default_augment(model), default_geometry(model))
    assert doc["geometry"] == ("relative" if model == "gnn" else "absolute")


def test_dataset_defaults_name_registered_versions_and_fields():
    """DATASET_DEFAULTS (what train and reproduce add for a dataset version): known presets, models
    and TrainConfig fields only, each a valid config; other versions and models are untouched."""
    import dataclasses

    from fnlp_bench.data import PRESETS
    from fnlp_bench.learn import DATASET_DEFAULTS, MODEL_NAMES

    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    for version, per_model in DATASET_DEFAULTS.items():
        assert version in PRESETS, version
        for model, over in per_model.items():
            assert model in MODEL_NAMES and set(over) <= fields, (version, model)
            cfg = default_config(model, version)
            assert all(getattr(cfg, k) == v for k, v in over.items())
    assert default_config("gnn", "quick-v8").ema == 0.995
    assert default_config("gnn", "quick-v8", ema=0.0) == default_config("gnn", "quick-v7") == default_config("gnn")
    assert default_config("mlp", "quick-v8") == default_config("mlp")


def test_bench_infer_reports_throughput_shape(data, tmp_path):
    """`fnlp-bench bench infer` (JSON shape only; timing is printed, never asserted)."""
    d, recs = data
    train(_fast("gnn"), d, tmp_path / "g", progress=False)
    b = bench_infer(tmp_path / "g", d, split="actions", repeats=2)
    assert b["model"] == "gnn" and b["split"] == "actions" and b["repeats"] == 2
    assert b["n_nlps"] == len(recs["actions"]) and b["nlps_per_s"] > 0
    with pytest.raises(UserError, match="blocks.h5 not found"):
        bench_infer(tmp_path / "g", d, split="blocks")


def test_gnn_with_one_message_network_per_subtype(data, tmp_path):
    d, _ = data
    cfg = _fast("gnn", epochs=2, messages="subtype")
    assert cfg.edge_arity == SUBTYPE_EDGE_ARITY and "Kin/pick" in cfg.edge_arity
    run = tmp_path / "sub"
    train(cfg, d, run, progress=False)
    m, back = load_model(run)
    assert back.messages == "subtype" and set(m.message) == set(SUBTYPE_EDGE_ARITY)
    p = predict(m, back, d, "actions")
    assert p and all(((v >= 0) & (v <= 1)).all() for v in p.values())
    with pytest.raises(UserError, match="messages must be"):
        TrainConfig(model="gnn", messages="per-type")


@pytest.mark.parametrize("geometry", ["relative", "invariant"])
def test_gnn_with_relative_geometry_trains_saves_and_reloads(data, tmp_path, geometry):
    d, _ = data
    run = tmp_path / geometry
    train(_fast("gnn", epochs=2, geometry=geometry), d, run, progress=False)
    m, back = load_model(run)
    assert back.geometry == geometry and m.geometry == geometry
    p1 = predict(m, back, d, "actions")
    assert p1 and all(((p1[k] >= 0) & (p1[k] <= 1)).all() for k in p1)
    r = json.loads((run / "metrics.json").read_text())
    src = load_source(back, d, "train")
    again = _evaluate(m, src, split_train_val(src, d)[1], back, r["infeasible_weight"])
    assert again["loss"] == pytest.approx(r["best"]["loss"], rel=1e-5)  # the trained model, reloaded
    with pytest.raises(UserError, match="geometry=relative is implemented for the gnn only"):
        train(_fast("mlp", geometry="relative"), d, tmp_path / "m", progress=False)
    assert not (tmp_path / "m").exists()

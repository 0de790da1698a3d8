"""The rule baseline (fnlp_bench.learn.rule): its flags against the variable names, the choice on
validation only, and the round trip through a run folder like any model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fnlp_bench.core.sampling import instance
from fnlp_bench.learn import MODEL_NAMES, MLPData, build_model, load_model, save_run, default_config
from fnlp_bench.learn.rule import RULE_LOGIT, RULES, RuleModel, fit_rule, rule_flags
from fnlp_bench.learn.sources import forward
from fnlp_bench.nlp import build_nlp
from fnlp_bench.nlp.features import node_features


def _record(seed: int, nlp_id: str) -> dict:
    scene, actions = instance(seed)
    nlp = build_nlp(scene, actions, x0=False)
    vs = nlp.variables
    return {"nlp_id": nlp_id, "scene_json": scene.to_json(), "actions": [str(a) for a in actions],
            "features": node_features(nlp),
            "variables": {"name": [v.name for v in vs], "t": [int(v.t) for v in vs], "entity": [v.entity for v in vs]},
            "y": np.ones(len(vs), np.float32)}


def _expected(rec: dict, rule: str) -> np.ndarray:
    """The rule's flags from the action strings and the variable names (an independent reading)."""
    names = set()
    for k, a in enumerate(rec["actions"], start=1):
        tok = a.split()
        if tok[0] != "handover":
            continue
        giver, receiver, obj = tok[1], tok[2], tok[3]
        robots, poses = {f"q[{giver},{k}]", f"q[{receiver},{k}]"}, {f"A[{obj},{k}]", f"a[{obj},{k}]"}
        names |= {"handover": robots | poses, "handover-robots": robots, "handover-object": poses,
                  "handover-keyframe": {n for n, t in zip(rec["variables"]["name"], rec["variables"]["t"]) if t == k},
                  "all-feasible": set()}[rule]
    return np.array([n in names for n in rec["variables"]["name"]])


@pytest.fixture(scope="module")
def records():
    # seed 8: two handovers (r1 -> r0, then r0 -> r1); seed 0: no handover (checked below)
    return [_record(8, "h-0"), _record(0, "n-0"), _record(8, "h-1")]


def test_rule_is_a_registered_model():
    assert "rule" in MODEL_NAMES and isinstance(build_model("rule"), RuleModel)
    assert RULES["handover"].startswith("the giver's and receiver's configurations and the object's poses")


@pytest.mark.parametrize("rule", list(RULES))
def test_flags_match_the_variable_names(records, rule):
    assert any(a.startswith("handover") for a in records[0]["actions"])
    assert not any(a.startswith("handover") for a in records[1]["actions"])
    data = MLPData(records)
    b = data.batch(range(len(records)))
    got = rule_flags(rule, b).numpy()
    want = np.concatenate([_expected(r, rule) for r in records])
    np.testing.assert_array_equal(got, want)
    if rule == "handover":
        assert want.sum() == 2 * 2 * 4  # two NLPs x two handovers x (2 configurations + 2 object poses)


def test_model_logits_and_choice_on_validation_only(records):
    # labels: exactly the handover-robots rule's flags, on every NLP
    recs = [dict(r, y=(~_expected(r, "handover-robots")).astype(np.float32)) for r in records]
    data = MLPData(recs)
    model, metrics = fit_rule(data, [0, 1, 2], n_train=0)
    assert metrics["rule"] == "handover-robots" and model.rule_name == "handover-robots"
    assert metrics["validation"]["handover-robots"]["balanced_acc"] == 1.0
    assert metrics["validation"]["handover"]["balanced_acc"] < 1.0
    # the validation part decides: on NLP 1 alone (no handover, feasible variables only) every rule
    # scores 1, and the tie goes to the earliest rule of RULES
    _, only = fit_rule(data, [1], n_train=2)
    assert only["rule"] == "handover" and only["n_val_nlps"] == 1
    b = data.batch([0])
    logit = forward(model, b)
    assert set(torch.unique(logit).tolist()) == {-RULE_LOGIT, RULE_LOGIT}
    np.testing.assert_array_equal((torch.sigmoid(logit) < 0.5).numpy(), _expected(recs[0], "handover-robots"))


def test_run_folder_round_trip(records, tmp_path):
    data = MLPData(records)
    model, metrics = fit_rule(data, [0, 1, 2], n_train=0)
    save_run(tmp_path, model, default_config("rule"), metrics)
    again, config = load_model(tmp_path)
    assert config.model == "rule" and again.rule_name == model.rule_name
    b = data.batch([0, 1, 2])
    assert torch.equal(forward(again, b), forward(model, b))

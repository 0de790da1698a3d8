"""Fault injection into the label guards: a lying oracle (false infeasible verdicts on purpose)
must be caught by labelling's guard (fnlp_bench.conflicts.guard) and its re-solves
(fnlp_bench.conflicts.labels), tampered MIS must fail certification (fnlp_bench.conflicts.certify),
and tampered labels must fail ``validate``'s re-certification (fnlp_bench.data.validate)."""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from fnlp_bench.conflicts import CachedOracle, SolverOracle, Verdict, certify_mis, label_nlp
from fnlp_bench.conflicts import labels as labels_mod
from fnlp_bench.core.actions import Action
from fnlp_bench.core.scene import Object, Robot, Scene, Table
from fnlp_bench.errors import UserError
from fnlp_bench.nlp import build_nlp

validate_mod = importlib.import_module("fnlp_bench.data.validate")  # the package exports the function

TABLE = Table("table", 0.0, 0.0, 0.0, (2.3, 1.24, 0.1), 0.6)
ROBOTS = (Robot("r0", -0.4, -0.3, 0.6, math.pi / 2), Robot("r1", 0.4, -0.3, 0.6, math.pi / 2))
NEAR_PAD = Table("pad0", -0.75, 0.0, 0.0, (0.2, 0.2, 0.04), 0.64)
FAR_PAD = Table("pad0", 0.95, 0.3, 0.0, (0.2, 0.2, 0.04), 0.64)
BLOCK = Object("b0", "block", (0.06, 0.15, 0.09), "table", (-0.4, 0.15, 0.0))
IDLE = Object("b1", "block", (0.06, 0.15, 0.09), "table", (0.4, 0.15, 0.0))
PICK_PLACE = [Action("pick", "r0", "b0"), Action("place", "r0", "b0", "pad0")]
PLACE_MIS = frozenset({"a[b0,1]", "a[b0,2]", "q[r0,2]"})  #: the far pad is out of r0's reach
LIE = frozenset({"q[r0,1]", "a[b0,1]", "A[b0,1]"})  #: the (feasible) pick, reported infeasible


def _nlp(pad, *objects):
    scene = Scene((TABLE, pad), ROBOTS, objects or (BLOCK,))
    scene.validate()
    return build_nlp(scene, PICK_PLACE)


class LyingOracle(SolverOracle):
    """The solver oracle, except that every superset of ``lie`` is reported infeasible (and no
    witness satisfies it); ``strip``: feasible verdicts carry no witness."""

    def __init__(self, nlp, lie, strip: bool = False, **kw):
        super().__init__(nlp, **kw)
        self.lie, self.strip = frozenset(lie), strip

    def __call__(self, subset, warm_start=None):
        if self.lie <= set(subset):
            self.calls_infeasible += 1
            return Verdict(False, None, 0.0)
        v = super().__call__(subset, warm_start)
        return Verdict(True, None, v.solve_time_s) if (v.feasible and self.strip) else v

    def witness_satisfies(self, witness, subset):
        return not self.lie <= set(subset) and super().witness_satisfies(witness, subset)


@pytest.fixture(scope="module")
def feasible_nlp():
    return _nlp(NEAR_PAD)


@pytest.fixture(scope="module")
def infeasible_nlp():
    return _nlp(FAR_PAD)


def test_the_honest_labels(feasible_nlp, infeasible_nlp):
    assert label_nlp(feasible_nlp).feasible
    lab = label_nlp(infeasible_nlp)
    assert not lab.feasible and lab.mis == [PLACE_MIS] and lab.certified == [True] and lab.complete
    assert lab.dropped_false_mis == 0


def test_a_false_conflict_of_a_feasible_nlp_is_refuted_and_the_nlp_relabelled_feasible(feasible_nlp):
    lab = label_nlp(feasible_nlp, cached=CachedOracle(LyingOracle(feasible_nlp, LIE)))
    assert lab.feasible and lab.mis == [] and lab.stopped_by == "recheck"
    assert lab.dropped_false_mis == 1 and (lab.y == 1).all()


def test_a_false_conflict_beside_a_real_one_is_dropped(infeasible_nlp):
    nlp = infeasible_nlp
    lab = label_nlp(nlp, cached=CachedOracle(LyingOracle(nlp, LIE)))
    assert not lab.feasible and lab.mis == [PLACE_MIS] and lab.certified == [True]
    assert lab.dropped_false_mis == 1 and not lab.complete  # a dropped conflict leaves the enumeration unproven
    assert [nlp.variable_names[i] for i in np.flatnonzero(lab.y == 0)] == sorted(PLACE_MIS, key=nlp._index.get)


def test_a_false_conflict_without_witnesses_is_dropped_by_the_full_restart_resolve(feasible_nlp, monkeypatch):
    """No witness to refute it from (the guard returns None): the re-solve with the full restarts
    (the enumeration ran with fewer) finds the solution and drops it."""
    monkeypatch.setattr(labels_mod, "SolverOracle",
                        lambda nlp, **kw: LyingOracle(nlp, LIE, strip=True, **kw))
    lab = label_nlp(feasible_nlp, restarts=2)
    assert lab.dropped_false_mis == 1 and lab.mis == [] and not lab.complete


def test_a_large_false_conflict_is_dropped_by_the_many_restart_recheck(monkeypatch):
    nlp = _nlp(NEAR_PAD, BLOCK, IDLE)
    big = frozenset(nlp.variable_names[:labels_mod.LARGE_MIS + 1])
    assert len(big) > labels_mod.LARGE_MIS and len(big) < len(nlp.variable_names)
    monkeypatch.setattr(labels_mod, "SolverOracle",
                        lambda nlp, **kw: LyingOracle(nlp, big, strip=True, **kw))
    lab = label_nlp(nlp, restarts=1)  # no fewer-restart search: only the large-MIS recheck can catch it
    assert lab.dropped_false_mis == 1 and lab.mis == [] and not lab.complete


def test_tampered_mis_fail_certification(infeasible_nlp):
    o = CachedOracle(SolverOracle(infeasible_nlp), cache=False, witness_check=False, warm_start=False)
    assert certify_mis(o, PLACE_MIS, require_witness=True)
    for v in PLACE_MIS:  # one variable short: feasible
        assert not certify_mis(o, PLACE_MIS - {v})
    assert not certify_mis(o, PLACE_MIS | {"q[r0,1]"})  # one too many: not minimal
    assert not certify_mis(o, LIE)  # a feasible set


# ----------------------------------------------------------------------------------------------
# validate's re-certification of stored labels
# ----------------------------------------------------------------------------------------------
def _record(nlp, nlp_id, feasible, mis):
    return {"nlp_id": nlp_id, "seed": 0, "scene_json": nlp.scene.to_json(), "actions": [str(a) for a in nlp.actions],
            "variables": {"name": nlp.variable_names}, "features": nlp.features(), "feasible": feasible,
            "mis": [sorted(nlp._index[v] for v in m) for m in mis]}


@pytest.fixture
def fake_dataset(monkeypatch):
    """validate() on records given here (checksums and manifest taken as verified)."""
    recs = []
    monkeypatch.setattr(validate_mod, "verify", lambda out: None)
    monkeypatch.setattr(validate_mod, "load_manifest", lambda out: {"counts": {"train": 1}, "schema_version": 0})
    monkeypatch.setattr(validate_mod, "iter_records", lambda out, split: iter(recs))
    return recs


def test_validate_accepts_true_labels(fake_dataset, feasible_nlp, infeasible_nlp, tmp_path):
    fake_dataset += [_record(feasible_nlp, "train-000000", True, []),
                     _record(infeasible_nlp, "train-000001", False, [PLACE_MIS])]
    out = validate_mod.validate(tmp_path, sample=2)
    assert out["ok"] and out["recertified"]["train"] == {"nlps": 2, "mis_recertified": 1, "relabelled": 0}


def test_validate_reruns_the_labelling_of_a_feasible_nlp_its_resolves_miss(fake_dataset, feasible_nlp,
                                                                           infeasible_nlp, tmp_path, monkeypatch):
    """A feasible label whose witness came from labelling's recheck (the plain re-solves miss it,
    simulated here) is certified by running the NLP's labelling again with the dataset's preset;
    a feasible flag on an infeasible NLP still fails."""
    import dataclasses

    import fnlp_bench.solve as solve_pkg

    real = solve_pkg.solve

    def whole_nlp_missed(nlp, subset=None, **kw):
        r = real(nlp, subset, **kw)
        return dataclasses.replace(r, feasible=False, witness=None) if subset is None else r

    monkeypatch.setattr(solve_pkg, "solve", whole_nlp_missed)  # validate's own solves; labelling keeps its own
    monkeypatch.setattr(validate_mod, "load_manifest", lambda out: {"counts": {"train": 1}, "schema_version": 0,
                                                                    "config": {"preset": {"name": "tiny-v2"}}})
    fake_dataset.append(_record(feasible_nlp, "train-000000", True, []))
    assert validate_mod.validate(tmp_path, sample=1)["recertified"]["train"]["relabelled"] == 1
    fake_dataset[:] = [dict(_record(infeasible_nlp, "train-000001", False, [PLACE_MIS]), feasible=True, mis=[])]
    with pytest.raises(UserError, match="nor by running its labelling again"):
        validate_mod.validate(tmp_path, sample=1)


@pytest.mark.parametrize("tamper,match", [
    ("feasible-flag", "labelled feasible but no witness found"),
    ("mis-short", "is feasible on re-solve"),
    ("mis-long", "is not minimal"),
    ("variables", "stored variables differ"),
    ("features", "stored features differ"),
])
def test_validate_refuses_tampered_labels(fake_dataset, infeasible_nlp, tmp_path, tamper, match):
    r = _record(infeasible_nlp, "train-000007", False, [PLACE_MIS])
    if tamper == "feasible-flag":
        r.update(feasible=True, mis=[])
    elif tamper == "mis-short":
        r["mis"] = [sorted(infeasible_nlp._index[v] for v in PLACE_MIS - {"q[r0,2]"})]
    elif tamper == "mis-long":
        r["mis"] = [sorted(infeasible_nlp._index[v] for v in PLACE_MIS | {"q[r0,1]"})]
    elif tamper == "variables":
        r["variables"] = {"name": list(reversed(infeasible_nlp.variable_names))}
    elif tamper == "features":
        r["features"] = np.asarray(r["features"]) + 0.01
    fake_dataset.append(r)
    with pytest.raises(UserError, match=match) as e:
        validate_mod.validate(tmp_path, sample=1)
    assert "train-000007" in str(e.value)

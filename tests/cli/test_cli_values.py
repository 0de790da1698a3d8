"""Success-path CLI output checked by value, not only by key: ``solve`` and ``extract`` on crafted
instances (their JSON re-derived in process: the NLP's size, the witness file re-checked by the
constraints and PyBullet, the conflict re-certified by a fresh oracle).  ``train`` / ``evaluate``
values and refusals: tests/learn/test_run_integrity.py."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fnlp_bench.conflicts import CachedOracle, SolverOracle, certify_mis
from fnlp_bench.core.actions import parse_actions
from fnlp_bench.core.scene import Object, Robot, Scene, Table
from fnlp_bench.nlp import build_nlp
from fnlp_bench.solve import FEASIBILITY_TOL, check_witness

TABLE = Table("table", 0.0, 0.0, 0.0, (2.3, 1.24, 0.1), 0.6)
ROBOTS = (Robot("r0", -0.4, -0.3, 0.6, math.pi / 2), Robot("r1", 0.4, -0.3, 0.6, math.pi / 2))
BLOCK = Object("b0", "block", (0.06, 0.15, 0.09), "table", (-0.4, 0.15, 0.0))
ACTIONS = "pick r0 b0\nplace r0 b0 pad0\n"


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fnlp_bench.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def _files(tmp_path: Path, pad_xy) -> tuple[Path, Path, object]:
    scene = Scene((TABLE, Table("pad0", *pad_xy, 0.0, (0.2, 0.2, 0.04), 0.64)), ROBOTS, (BLOCK,))
    scene.validate()
    (tmp_path / "scene.json").write_text(scene.to_json())
    (tmp_path / "actions.txt").write_text(ACTIONS)
    return tmp_path / "scene.json", tmp_path / "actions.txt", build_nlp(scene, parse_actions(ACTIONS))


def test_solve_values_and_witness_file(tmp_path):
    s, a, nlp = _files(tmp_path, (-0.75, 0.0))
    r = cli("solve", "--scene", str(s), "--actions", str(a), "--witness-out", str(tmp_path / "w.json"))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["actions"] == ACTIONS.split("\n")[:2]
    assert out["feasible"] is True and out["status"] == "solved" and out["certificate"] is None
    assert out["n_variables"] == len(nlp.variables) == 12 and out["n_constraints"] == len(nlp.constraints)
    assert 0 <= out["max_violation"] <= 10 * FEASIBILITY_TOL
    pb = out["pybullet_check"]
    assert pb["ok"] is True and pb["failures"] == [] and pb["n_frames"] == 1 and pb["max_frame_error"] <= 1e-4
    assert pb["n_distances"] == sum(c.type == "Collision" or (c.type == "PoseDiff" and c.subtype in ("table", "object"))
                                    for c in nlp.constraints)  # every collision row and every resting object
    w = {k: np.asarray(v, dtype=float) for k, v in json.loads((tmp_path / "w.json").read_text()).items()}
    assert set(w) == set(nlp.variable_names)
    assert nlp.max_violation(w) == pytest.approx(out["max_violation"], abs=1e-9)  # the witness it reported
    rep = check_witness(nlp, w)
    assert rep.ok and rep.min_distance == pytest.approx(pb["min_distance"])


def test_solve_and_extract_values_on_an_out_of_reach_place(tmp_path):
    s, a, nlp = _files(tmp_path, (0.95, 0.3))  # the pad 1.4 m from r0
    r = cli("solve", "--scene", str(s), "--actions", str(a))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["feasible"] is False and out["status"] == "certified"
    assert out["certificate"].startswith("r0 cannot reach b0") and "Kin/place" in out["certificate"]
    r = cli("extract", "--scene", str(s), "--actions", str(a), "--method", "quickxplain")
    assert r.returncode == 0, r.stderr
    ex = json.loads(r.stdout)
    assert ex["feasible"] is False and ex["method"] == "quickxplain" and ex["certified"] == [True]
    assert [sorted(c) for c in ex["conflicts"]] == [sorted(["a[b0,1]", "a[b0,2]", "q[r0,2]"])]
    calls = ex["calls"]
    assert calls["total"] == calls["feasible"] + calls["infeasible"] > 0
    fresh = CachedOracle(SolverOracle(nlp), cache=False, witness_check=False, warm_start=False)
    assert certify_mis(fresh, ex["conflicts"][0], require_witness=True)

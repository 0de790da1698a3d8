"""``solve`` exits with WITNESS_CHECK_EXIT (3) and one ``error:`` line when its witness fails the PyBullet check."""

from __future__ import annotations

import json

from typer.testing import CliRunner

import fnlp_bench.solve as solve_pkg
from fnlp_bench.cli import app
from fnlp_bench.cli.nlp import WITNESS_CHECK_EXIT
from fnlp_bench.solve import CheckReport


def test_solve_exit_code_when_the_witness_fails_pybullet(monkeypatch):
    runner = CliRunner()
    args = ["solve", "--seed", "3", "--actions-len", "4"]
    ok = runner.invoke(app, args)
    assert ok.exit_code == 0, ok.output
    summary = json.loads(ok.stdout)
    assert summary["feasible"] is True and summary["pybullet_check"]["ok"] is True

    failing = CheckReport(ok=False, max_frame_error=0.02, failures=["keyframe 1: r0 grasp frame off by 2.00e-02 for A"])
    monkeypatch.setattr(solve_pkg, "check_witness", lambda nlp, witness: failing)
    bad = runner.invoke(app, args)
    assert bad.exit_code == WITNESS_CHECK_EXIT == 3
    out = json.loads(bad.stdout)  # the summary is still printed, with the failed check
    assert out["feasible"] is True and out["pybullet_check"]["ok"] is False
    errors = [line for line in bad.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "fails the PyBullet check (keyframe 1: r0 grasp frame off" in errors[0]

    unchecked = runner.invoke(app, [*args, "--no-check"])  # no check, nothing to fail
    assert unchecked.exit_code == 0 and json.loads(unchecked.stdout)["pybullet_check"] is None

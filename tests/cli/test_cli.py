"""The command line: JSON output, exit code 2 with one-line errors for bad input, end-to-end runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def run(*args: str, cwd: Path | None = None, module: str = "fnlp_bench.cli") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


BANNER = "pybullet build time"


def assert_user_error(r: subprocess.CompletedProcess, fragment: str) -> None:
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and fragment in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert r.stdout == ""


def test_solve_random_instance_prints_summary():
    r = run("solve", "--seed", "3", "--actions-len", "4")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("feasible", "max_violation", "n_variables", "n_constraints", "n_free_scalars",
                "solve_time_s", "restarts", "pybullet_check"):
        assert key in out
    assert out["n_variables"] == 5 * (2 + 5 * 2)  # 5 keyframes x (2 robots + A and a of 5 objects)
    assert BANNER not in r.stdout + r.stderr  # PyBullet was imported (and connected) silently
    if out["feasible"]:
        assert out["pybullet_check"]["ok"] is True
        assert out["max_violation"] <= 1e-4


def test_scene_files_round_trip_and_bad_files(tmp_path):
    scene, acts = tmp_path / "s.json", tmp_path / "a.txt"
    r = run("scene", "--seed", "1", "--out", str(scene), "--actions-out", str(acts), "--actions-len", "2")
    assert r.returncode == 0, r.stderr
    r = run("solve", "--scene", str(scene), "--actions", str(acts), "--no-check")
    assert r.returncode == 0 and "feasible" in json.loads(r.stdout)

    bad = tmp_path / "bad.json"
    bad.write_text('{"tables": [], "robots": [], "objects": [}')
    assert_user_error(run("solve", "--scene", str(bad), "--actions", str(acts)), "bad.json")
    wrong = tmp_path / "wrong.txt"
    wrong.write_text("pick r0 b0\nplace r0 b1 table\n")
    assert_user_error(run("solve", "--scene", str(scene), "--actions", str(wrong)), "step 2")
    unknown = tmp_path / "unknown.txt"
    unknown.write_text("pick r7 b0\n")
    assert_user_error(run("solve", "--scene", str(scene), "--actions", str(unknown)), "r7")


def test_unknown_names_exit_2(tmp_path):
    assert_user_error(run("extract", "--method", "quickxplian"), "did you mean 'quickxplain'")
    assert_user_error(run("generate", "--preset", "quik", "--out", str(tmp_path / "d")), "did you mean 'quick'")
    assert_user_error(run("train", "--model", "gnnn", "--data", str(tmp_path)), "did you mean 'gnn'")
    assert_user_error(run("train", "--geometry", "polar", "--data", str(tmp_path)), "unknown geometry 'polar'")
    assert_user_error(run("evaluate", "--run", str(tmp_path / "none"), "--data", str(tmp_path)), "model.pt")
    assert not (tmp_path / "d").exists() or not (tmp_path / "d" / "manifest.json").exists()


def test_usage_errors_exit_2_without_traceback(tmp_path):
    # an unknown option and an extra argument are click usage errors (raised by typer's vendored
    # click in typer >= 0.20): the usage line and the message, exit 2, no traceback
    for args, fragment in ((("generate", "--bogus"), "No such option: --bogus"),
                           (("info", str(tmp_path / "a"), str(tmp_path / "b")), "unexpected extra argument")):
        r = run(*args)
        assert r.returncode == 2, r.stderr
        assert fragment in r.stderr and "Traceback" not in r.stderr and r.stdout == ""


def test_render_png(tmp_path):
    out = tmp_path / "scene.png"
    r = run("render", "--seed", "2", "--out", str(out), "--width", "160", "--height", "120")
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert_user_error(run("render", "--seed", "2", "--out", str(tmp_path / "x.jpg")), ".png")


@pytest.mark.slow
def test_reproduce_tiny_end_to_end(tmp_path):
    r = run("reproduce", "--preset", "tiny", "--root", str(tmp_path), "--workers", "2")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for name in ("table1.md", "table2.csv", "table3.md", "accuracy.png"):
        assert Path(out["report"][name]).exists()
    # a second run skips everything that is done
    r2 = run("reproduce", "--preset", "tiny", "--root", str(tmp_path), "--workers", "2")
    assert r2.returncode == 0 and "skipped" in r2.stderr and "evaluate" not in r2.stderr
    # an evaluation (or Table III) of other data than the folder's is redone, not reused
    run_dir = tmp_path / "runs" / "tiny-v1" / "gnn-seed0"
    sha = (run_dir / "evaluation.dataset").read_text().strip()
    assert sha == json.loads(Path(out["leaderboard"], "table3.json").read_text())["dataset_sha256"]
    (run_dir / "evaluation.dataset").write_text("0" * 64 + "\n")
    r3 = run("reproduce", "--preset", "tiny", "--root", str(tmp_path), "--workers", "2")
    assert r3.returncode == 0 and "evaluate gnn seed 0" in r3.stderr and "evaluate mlp seed 0" not in r3.stderr
    assert (run_dir / "evaluation.dataset").read_text().strip() == sha
    assert "Table III: done, skipped" in r3.stderr
    # a Table III computed with another trained GNN is redone
    import hashlib

    t3 = Path(out["leaderboard"], "table3.json")
    doc = json.loads(t3.read_text())
    assert doc["gnn_model_sha256"] == hashlib.sha256((run_dir / "model.pt").read_bytes()).hexdigest()
    t3.write_text(json.dumps({**doc, "gnn_model_sha256": "0" * 64}))
    r4 = run("reproduce", "--preset", "tiny", "--root", str(tmp_path), "--workers", "2")
    assert r4.returncode == 0 and "Table III on 1 infeasible NLPs" in r4.stderr, r4.stderr
    assert json.loads(t3.read_text())["gnn_model_sha256"] == doc["gnn_model_sha256"]


def test_help_and_json_commands_print_no_pybullet_banner(tmp_path):
    for module in ("fnlp_bench.cli", "fnlp_bench"):  # python -m fnlp_bench works too
        r = run("--help", module=module)
        assert r.returncode == 0 and "reproduce" in r.stdout, r.stderr
        assert BANNER not in r.stdout + r.stderr
    r = run("scene", "--seed", "1", "--out", str(tmp_path / "s.json"))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["robots"] == 2  # stdout is exactly one JSON document
    assert BANNER not in r.stdout + r.stderr
    r = run("render", "--seed", "3", "--keyframe", "2", "--out", str(tmp_path / "k.png"), "--width", "64",
            "--height", "48")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"out": str(tmp_path / "k.png"), "keyframe": 2, "action": "place r1 o1 pad1"}
    assert (tmp_path / "k.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert BANNER not in r.stdout + r.stderr


def _defaults(*path: str) -> dict:
    import typer

    from fnlp_bench.cli import app

    cmd = typer.main.get_command(app)
    for name in path:
        cmd = cmd.commands[name]
    return {p.name: p.default for p in cmd.params}


def test_default_folders_follow_the_quick_preset():
    from fnlp_bench.cli.common import DEFAULT_DATA, DEFAULT_LEADERBOARD
    from fnlp_bench.data import get_preset

    quick = get_preset("quick").name  # what 'reproduce --preset quick' writes: data/<it>, leaderboard/<it>
    assert DEFAULT_DATA == Path("data") / quick and DEFAULT_LEADERBOARD == Path("leaderboard") / quick
    for cmd in (("train",), ("evaluate",), ("tune",), ("table3",), ("bench", "infer")):
        assert Path(_defaults(*cmd)["data"]) == DEFAULT_DATA, cmd
    assert Path(_defaults("report")["leaderboard"]) == DEFAULT_LEADERBOARD
    assert Path(_defaults("table3")["out"]) == DEFAULT_LEADERBOARD / "table3.json"
    assert _defaults("generate")["out"] is None  # data/<versioned preset name>
    for cmd in (("bench", "solve"), ("bench", "extract")):
        assert "json_out" not in _defaults(*cmd)


def test_train_takes_its_defaults_from_the_learn_config(monkeypatch, tmp_path):
    from typer.testing import CliRunner

    import fnlp_bench.cli.learn as cli_learn
    import fnlp_bench.learn as learn
    from fnlp_bench.cli import app

    seen = []
    monkeypatch.setattr(learn, "train", lambda cfg, data, out, progress, **kw: seen.append((cfg, out)) or {"ok": 1})
    version = ["quick-v7"]
    monkeypatch.setattr(cli_learn, "dataset_preset", lambda data: version[0])
    r = CliRunner().invoke(app, ["train", "--model", "mlp", "--data", str(tmp_path)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["train", "--data", str(tmp_path), "--epochs", "7", "--seed", "2"])
    assert r.exit_code == 0, r.output
    assert seen[0] == (learn.default_config("mlp"), Path("runs") / "mlp-seed0")
    assert seen[1] == (learn.default_config("gnn", epochs=7, seed=2), Path("runs") / "gnn-seed2")
    # a dataset version with its own defaults (DATASET_DEFAULTS): they apply, given options win
    version[0] = "quick-v8"
    r = CliRunner().invoke(app, ["train", "--data", str(tmp_path), "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["train", "--data", str(tmp_path), "--ema", "0", "--out", str(tmp_path / "b")])
    assert r.exit_code == 0, r.output
    assert seen[2][0] == learn.default_config("gnn", "quick-v8") and seen[2][0].ema == 0.995
    assert seen[3][0].ema == 0.0


def test_train_of_no_dataset_is_a_one_line_error(tmp_path):
    from typer.testing import CliRunner

    from fnlp_bench.cli import app

    r = CliRunner().invoke(app, ["train", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and not (tmp_path / "run").exists(), r.output

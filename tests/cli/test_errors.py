"""The CLI's one error handler: each known cause of a traceback (issue #21) is one ``error:`` line, exit 2.

Each case runs in-process through typer's CliRunner (the handler is the app's top-level group, so
it is the same path as the console script) in a fresh folder with a few prepared inputs, and must
exit 2 with exactly one line on stderr, starting ``error:`` and naming the problem, nothing on
stdout, no traceback, and no file left behind besides the inputs.  Usage errors (a negative
``--seed``, ``--blocks 0``) are typer's: exit 2 with its usage text, naming the option.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import traceback
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fnlp_bench.cli import app
from fnlp_bench.cli.common import describe_error
from fnlp_bench.core import format_actions, instance
from fnlp_bench.errors import UserError


@pytest.fixture
def inputs(tmp_path, monkeypatch) -> Path:
    """A folder (the working directory) with a valid scene and actions and a few broken inputs."""
    sc, acts = instance(np.random.default_rng(1), robots=2, blocks=3, obstacles=1, length=2)
    (tmp_path / "s.json").write_text(sc.to_json())
    (tmp_path / "a.txt").write_text(format_actions(acts))
    (tmp_path / "latin1.json").write_bytes(b"\xff\xfe{}")
    (tmp_path / "latin1.txt").write_bytes(b"pick r0 b0\n\xff\n")
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    huge = json.loads(sc.to_json())
    huge["robots"][0]["x"] = 10 ** 400
    (tmp_path / "huge.json").write_text(json.dumps(huge))
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("")
    monkeypatch.chdir(tmp_path)
    return tmp_path


# (arguments, a fragment of the error line); every command fails before any work is done or written
USER_ERRORS = [
    (["solve", "--scene", "latin1.json", "--actions", "a.txt"], "latin1.json' is not UTF-8"),
    (["solve", "--scene", "s.json", "--actions", "latin1.txt"], "latin1.txt' is not UTF-8"),
    (["solve", "--scene", "deep.json", "--actions", "a.txt"], "deep.json' is nested too deeply"),
    (["solve", "--scene", "huge.json", "--actions", "a.txt"], "huge.json' holds a number too large"),
    (["render", "--scene", "huge.json", "--out", "x.png"], "huge.json' holds a number too large"),
    (["solve", "--scene", "adir", "--actions", "a.txt"], "adir"),
    (["solve", "--scene", "s.json", "--actions", "adir"], "adir"),
    (["solve", "--scene", "s.json", "--actions", "afile"], "no actions found"),
    (["solve", "--seed", "3", "--witness-out", "adir"], "--witness-out adir: is a folder"),
    (["solve", "--seed", "3", "--witness-out", "afile/w.json"], "afile is a file, not a folder"),
    (["scene", "--out", "adir"], "--out adir: is a folder"),
    (["scene", "--out", "afile/s.json"], "afile is a file, not a folder"),
    (["scene", "--out", "new.json", "--actions-out", "adir"], "--actions-out adir: is a folder"),
    (["render", "--out", "afile/x.png"], "afile is a file, not a folder"),
    (["generate", "--preset", "tiny", "--out", "afile", "--no-progress"], "--out afile: is a file"),
    (["generate", "--preset", "tiny", "--out", "afile/d", "--no-progress"], "afile is a file, not a folder"),
    (["generate", "--preset", "tiny", "--out", "d", "--scheduler", "nonsense", "--no-progress"],
     "--scheduler 'nonsense' is not a scheduler address"),
    (["generate", "--preset", "tiny", "--out", "d", "--scheduler", "tcp://127.0.0.1:1", "--connect-timeout",
      "0.5", "--no-progress"], "no Dask scheduler answered at tcp://127.0.0.1:1"),
    (["train", "--out", "afile", "--data", "nodata"], "--out afile: is a file"),
    (["train", "--out", "afile/run", "--data", "nodata"], "afile is a file, not a folder"),
    (["train", "--lr", "-1", "--out", "run", "--data", "nodata"], "lr: expected a finite number > 0"),
    (["train", "--lr", "nan", "--out", "run", "--data", "nodata"], "lr: expected a finite number > 0"),
    (["train", "--lr", "inf", "--out", "run", "--data", "nodata"], "lr: expected a finite number > 0"),
    (["tune", "--out", "afile", "--data", "nodata"], "--out afile: is a file"),
    (["predict", "--run", "adir", "--out", "p.json", "--data", "nodata"], "no model.pt"),
]


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.parametrize("args,fragment", USER_ERRORS, ids=[" ".join(a[:3]) for a, _ in USER_ERRORS])
def test_bad_input_is_one_error_line_and_leaves_nothing(inputs, args, fragment):
    before = _files(inputs)
    r = CliRunner().invoke(app, args)
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2, (r.exit_code, r.stderr, r.exception)
    assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert _files(inputs) == before  # no partial output, no stray .tmp


@pytest.mark.parametrize("args,option", [
    (["solve", "--seed", "-1"], "--seed"),
    (["scene", "--seed", "-1", "--out", "s2.json"], "--seed"),
    (["generate", "--preset", "tiny", "--seed", "-1", "--out", "d"], "--seed"),  # and no d/config.json
    (["train", "--seed", "-1", "--out", "run", "--data", "nodata"], "--seed"),
    (["solve", "--blocks", "0", "--obstacles", "0"], "--blocks"),
])
def test_out_of_range_options_are_usage_errors(inputs, args, option):
    before = _files(inputs)
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2 and option in r.stderr and "Usage:" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert _files(inputs) == before


def test_one_robot_odd_length_random_instance_solves(inputs):
    # seeds 3, 6, 7 drew a handover move with one robot (an internal error before the fix)
    for seed in (3, 6, 7):
        r = CliRunner().invoke(app, ["solve", "--robots", "1", "--actions-len", "7", "--seed", str(seed),
                                     "--restarts", "1", "--no-check"])
        assert r.exit_code == 0, r.stderr
        out = json.loads(r.stdout)
        assert len(out["actions"]) == 7 and not any(a.startswith("handover") for a in out["actions"])


def test_unexpected_exception_is_one_internal_error_line_and_debug_shows_the_traceback(inputs, monkeypatch):
    import fnlp_bench.cli.common as common

    def boom(*a, **k):
        raise ZeroDivisionError("boom\nsecond line")

    monkeypatch.setattr(common, "random_instance", boom)
    r = CliRunner().invoke(app, ["solve"])
    assert r.exit_code == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        "internal error: ZeroDivisionError: boom (please report; rerun with --debug for the traceback)"]
    assert r.stdout == ""
    r = CliRunner().invoke(app, ["--debug", "solve"])
    assert r.exit_code == 1 and "Traceback (most recent call last)" in r.stderr and "in boom" in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("internal error: ZeroDivisionError: boom")
    r = CliRunner().invoke(app, ["--debug", "solve", "--scene", "latin1.json", "--actions", "a.txt"])
    assert r.exit_code == 2 and "Traceback" in r.stderr and r.stderr.strip().splitlines()[-1].startswith("error: ")


def test_console_entry_point_uses_the_handler(inputs):
    repo = str(Path(__file__).resolve().parents[2])  # the package, wherever the test runs from
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [repo, os.environ.get("PYTHONPATH")]))}
    r = subprocess.run([sys.executable, "-m", "fnlp_bench", "solve", "--scene", "deep.json", "--actions", "a.txt"],
                       capture_output=True, text=True, timeout=300, env=env)
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("pybullet build time")]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: scene file"), r.stderr
    assert r.stdout == ""


def _raised(e: BaseException) -> BaseException:
    try:
        raise e
    except BaseException as caught:  # noqa: BLE001
        traceback.format_exc()
        return caught


class _FakeStorageError(Exception):
    pass


_FakeStorageError.__module__ = "sqlalchemy.exc"


@pytest.mark.parametrize("exc,fragment", [
    (UserError("bad thing; fix it"), "bad thing; fix it"),
    (FileNotFoundError(2, "No such file or directory", "x.json"), "x.json: no such file or folder"),
    (IsADirectoryError(21, "Is a directory", ".x.tmp-1", None, "out"), "out: is a folder"),
    (NotADirectoryError(20, "Not a directory", "f/x"), "f/x: a file is in the way"),
    (FileExistsError(17, "File exists", "f"), "f: a file is in the way"),
    (PermissionError(13, "Permission denied", "/root/x"), "/root/x: permission denied"),
    (TimeoutError("timed out"), "timed out"),
    (UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"), "not UTF-8"),
    (json.JSONDecodeError("Expecting value", "x", 0), "invalid JSON at line 1 column 1"),
    (RecursionError("maximum recursion depth exceeded"), "nested too deeply"),
    (_FakeStorageError("could not parse URL"), "check the --storage URL"),
])
def test_expected_error_classes_have_a_message(exc, fragment):
    msg = describe_error(_raised(exc))
    assert msg is not None and fragment in msg and "\n" not in msg


@pytest.mark.parametrize("exc", [ZeroDivisionError("x"), KeyError("k"), IndexError("i"), ValueError("v")])
def test_other_exceptions_are_internal_errors(exc):
    assert describe_error(exc) is None

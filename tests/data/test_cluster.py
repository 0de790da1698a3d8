"""``generate --scheduler tcp://...`` on a real ``dask scheduler`` / ``dask worker`` pair (loopback
only): the same bytes as local workers, and one-line errors for bad or dead addresses."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fnlp_bench.data import check_scheduler, check_workers, host_env, sha256_file
from fnlp_bench.errors import UserError

pytest.importorskip("distributed")

CLI = [sys.executable, "-m", "fnlp_bench.cli"]
ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1")
# two train shards of 3 NLPs, so that two workers both get one
TINY = ["generate", "--preset", "tiny", "--split", "train", "--limit", "6", "--seed", "0", "--no-progress"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    """End a process this test started, and its children (it leads its own process group)."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


@contextlib.contextmanager
def dask_cluster(tmp: Path, n_workers: int):
    """A ``dask scheduler`` on 127.0.0.1 (random port) and ``n_workers`` ``dask worker`` processes of
    one thread; yields the scheduler's address; always stops them all."""
    cwd = tmp / "cluster"  # not the folder the tests run generate from: --out must not depend on it
    cwd.mkdir()
    procs: list[subprocess.Popen] = []

    def start(*args: str, log: str) -> None:
        with open(cwd / log, "w") as f:
            # `python -m dask` is the `dask` command of this interpreter (not whichever is on PATH)
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", *args], cwd=cwd, env=ENV, stdout=f,
                                          stderr=subprocess.STDOUT, start_new_session=True))

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
              "scheduler.json", log="scheduler.log")
        deadline = time.monotonic() + 60
        while not (cwd / "scheduler.json").exists():
            assert procs[0].poll() is None and time.monotonic() < deadline, (cwd / "scheduler.log").read_text()
            time.sleep(0.1)
        time.sleep(0.2)  # the file is written in one go, but give it a moment
        address = json.loads((cwd / "scheduler.json").read_text())["address"]
        for i in range(n_workers):
            start("worker", address, "--nthreads", "1", "--no-dashboard", "--name", f"w{i}",
                  "--local-directory", str(cwd / f"w{i}"), log=f"worker{i}.log")
        yield address
    finally:
        for p in reversed(procs):
            _stop(p)


def _without_timings(obj):
    """The manifest less its measured times (keys ``*_s`` and ``*_s_*``), which differ between runs."""
    if isinstance(obj, dict):
        return {k: _without_timings(v) for k, v in obj.items() if not (k.endswith("_s") or "_s_" in k)}
    return obj


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=300)


def test_tcp_scheduler_gives_the_bytes_of_local_workers(tmp_path):
    with dask_cluster(tmp_path, n_workers=2) as address:
        assert address.startswith("tcp://127.0.0.1:")
        # a relative --out: the workers (another working folder) must get the absolute path
        r = _run(*TINY, "--scheduler", address, "--connect-timeout", "60", "--out", "A", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    r = _run(*TINY, "--workers", "1", "--out", "B", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    a, b = tmp_path / "A", tmp_path / "B"
    data = sorted(p.relative_to(a).as_posix() for p in a.rglob("*")
                  if p.is_file() and p.name != "manifest.json" and not p.name.endswith(".done.json"))
    assert "config.json" in data and "train.h5" in data and "README.md" in data
    assert "shards/variables/train-00001.parquet" in data and not any(f.startswith("shards/") and f.count("/") != 2
                                                                      for f in data)
    assert sum(f.endswith(".parquet") for f in data) == 8  # 2 shards x 4 tables
    assert data == sorted(p.relative_to(b).as_posix() for p in b.rglob("*")
                          if p.is_file() and p.name != "manifest.json" and not p.name.endswith(".done.json"))
    for f in data:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    man_a, man_b = (json.loads((d / "manifest.json").read_text()) for d in (a, b))
    assert "wall_s_this_run" in man_a["statistics"]["generation"]
    assert "wall_s_this_run" not in _without_timings(man_a)["statistics"]["generation"]
    assert _without_timings(man_a) == _without_timings(man_b)
    assert man_a["statistics"]["generation"]["nlps_labelled_this_run"] == 6


def _assert_one_line_error(r: subprocess.CompletedProcess, out: Path, words: str) -> None:
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert words in lines[0], r.stderr
    assert not out.exists()  # nothing written, so nothing can look complete


def test_scheduler_that_is_not_an_address(tmp_path):
    r = _run(*TINY, "--scheduler", "nonsense", "--out", "X", cwd=tmp_path)
    _assert_one_line_error(r, tmp_path / "X", "not a scheduler address; give tcp://HOST:PORT")


def test_unreachable_scheduler(tmp_path):
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    r = _run(*TINY, "--scheduler", address, "--connect-timeout", "1", "--out", "X", cwd=tmp_path)
    _assert_one_line_error(r, tmp_path / "X", f"no Dask scheduler answered at {address} within 1 s")


def test_a_server_that_is_not_a_scheduler(tmp_path):
    # what made distributed die with a MemoryError: any other service on the port (ssh here)
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]

    def serve():
        with contextlib.suppress(OSError):
            while True:
                conn, _ = srv.accept()
                with conn:
                    conn.sendall(b"SSH-2.0-OpenSSH_9.2p1\r\n" * 4)

    threading.Thread(target=serve, daemon=True).start()
    try:
        r = _run(*TINY, "--scheduler", f"127.0.0.1:{port}", "--connect-timeout", "2", "--out", "X", cwd=tmp_path)
    finally:
        srv.close()
    _assert_one_line_error(r, tmp_path / "X", "does not answer as a Dask scheduler")


def test_scheduler_without_workers(tmp_path):
    with dask_cluster(tmp_path, n_workers=0) as address:
        with pytest.raises(UserError, match=f"has no worker after 0.5 s; .*'dask worker {address}'"):
            check_scheduler(address, timeout=0.5)


def test_workers_must_share_the_folder_and_the_versions(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "config.json").write_text("{}\n")
    env = host_env()
    assert {"fnlp_bench", "numpy", "scipy", "pyarrow", "h5py", "hdf5", "python", "blas"} <= set(env)
    seen = {"config": sha256_file(out / "config.json"), "writable": True, "host": "h1", "env": env}
    check_workers({"tcp://w:1": seen}, out, env)  # the same config, the same versions
    with pytest.raises(UserError, match="does not see .*shared by every worker"):
        check_workers({"tcp://w:1": seen | {"config": None}}, out, env)
    with pytest.raises(UserError, match="cannot write"):
        check_workers({"tcp://w:1": seen | {"writable": False}}, out, env)
    with pytest.raises(UserError, match=r"worker tcp://w:2 on h2 has pyarrow 1.0 \(here .*\): files would not"):
        check_workers({"tcp://w:1": seen, "tcp://w:2": seen | {"host": "h2", "env": env | {"pyarrow": "1.0"}}},
                      out, env)

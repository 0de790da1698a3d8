"""Dataset generation: scene → sequence → NLP → solve → label → record, sharded and resumable.

Seeding (one path, from ``--seed`` to every instance): NLP ``index`` of split ``split`` uses the
integer seed ``instance_seed(seed, split, index)`` drawn from
``numpy.random.SeedSequence(entropy=seed, spawn_key=(split_id, index))``; that seed alone
determines its scene, its sequence, the NLP, the solver's restarts and so its labels.  Results
therefore do not depend on the number of workers, on the order in which shards run, or on
interruptions.

Work unit = shard: NLPs ``[k * shard_size, (k + 1) * shard_size)`` of one split, written by
:func:`fnlp_bench.data.parquet.write_shard` (temporary names, then ``os.replace``).  After its data
files, a shard writes ``progress/{shard}.done.json`` (file checksums and labelling times); a shard counts as
done only when that marker exists and the checksums match, so a crash or ``kill -9`` at any
moment loses at most the shards in flight, and a rerun recomputes exactly those.  Labelling
times (not deterministic) live only in the markers and the manifest's statistics, never in the
data files, which are byte-identical for the same preset and seed.

Execution: local processes (``workers``) by default; ``scheduler`` = a Dask distributed address
(``tcp://host:8786``) or ``local`` (a :class:`dask.distributed.LocalCluster` of ``workers``
processes) runs the same shard tasks on Dask.  A scheduler address is checked before anything is
written (syntax, a Dask scheduler answering within ``connect_timeout`` seconds, at least one
worker), then every worker must see ``out`` (a shared folder, same path) and run the same
versions as this process (:func:`host_env`); see ``docs/cluster.md``.
"""

from __future__ import annotations

import asyncio
import json
import multiprocessing as mp
import os
import platform
import re
import socket
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from importlib import metadata
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import pyarrow.parquet as pq

from fnlp_bench import __version__
from fnlp_bench.errors import UserError
from fnlp_bench.core.sampling import random_scene, random_sequence
from fnlp_bench.nlp import build_nlp
from fnlp_bench.data.hdf5 import write_hdf5_cache
from fnlp_bench.data.io import sha256_file, write_text_atomic
from fnlp_bench.data.layout import CARD_NAME, SHARDS_DIR, card_text, marker_path
from fnlp_bench.data.manifest import write_manifest, writer_versions, writing
from fnlp_bench.data.parquet import list_shards, write_shard
from fnlp_bench.data.presets import SPLITS, Preset, get_preset
from fnlp_bench.data.schema import SCHEMA_VERSION
from fnlp_bench.data.stats import dataset_statistics


CONNECT_TIMEOUT_S = 10.0  #: default seconds for a --scheduler address to answer and have a worker
_ADDRESS = re.compile(r"(?:tcp://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})")


def instance_seed(seed: int, split: str, index: int) -> int:
    """The integer seed of NLP ``index`` of ``split`` (see the module docstring)."""
    ss = np.random.SeedSequence(entropy=int(seed), spawn_key=(SPLITS.index(split), int(index)))
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(2))


def nlp_fields(nlp, scene, actions) -> dict:
    """The fields of a stored record that describe the NLP itself (docs/dataset.md): ``scene_json``,
    ``actions``, ``n_keyframes``, ``variables``, ``features``, ``constraints`` (the rest of a record
    is its id, seed and labels)."""
    idx = nlp._index
    return {
        "scene_json": scene.to_json(),
        "actions": [str(a) for a in actions],
        "n_keyframes": nlp.n_keyframes,
        "variables": {
            "name": [v.name for v in nlp.variables],
            "kind": [v.kind for v in nlp.variables],
            "cls": [v.cls for v in nlp.variables],
            "t": [int(v.t) for v in nlp.variables],
            "entity": [v.entity for v in nlp.variables],
            "dim": [int(v.dim) for v in nlp.variables],
        },
        "features": nlp.features(),
        "constraints": {
            "type": [c.type for c in nlp.constraints],
            "subtype": [c.subtype for c in nlp.constraints],
            "variables": [[idx[u] for u in c.variables] for c in nlp.constraints],
        },
    }


def make_record(preset: Preset, split: str, index: int, seed: int) -> tuple[dict, dict]:
    """Generate and label one NLP; returns ``(record, timing)``."""
    # lazy: the labeller loads SciPy, whose BLAS reads OPENBLAS_NUM_THREADS once, when it loads;
    # run_shard sets that variable first in every worker process
    from fnlp_bench.conflicts import label_nlp

    spec = preset.split(split)
    s = instance_seed(seed, split, index)
    rng = np.random.default_rng(s)
    scene = random_scene(rng, n_robots=spec.robots, n_blocks=spec.blocks, n_obstacles=spec.obstacles,
                         robot_layout=spec.robot_layout)
    length = int(rng.integers(spec.length[0], spec.length[1] + 1))
    actions = random_sequence(scene, length, rng, handover_weight=spec.handover_weight,
                              grasp_modes=spec.grasp_mix())
    t0 = time.perf_counter()
    nlp = build_nlp(scene, actions)
    build_s = time.perf_counter() - t0
    lab = label_nlp(nlp, seed=s % (2**31), **preset.labelling_options())
    idx = nlp._index
    record = {
        "nlp_id": f"{split}-{index:06d}",
        "split": split,
        "index": int(index),
        "seed": int(s),
        **nlp_fields(nlp, scene, actions),
        "feasible": bool(lab.feasible),
        "y": lab.y.astype(np.int8),
        "mis": [sorted(idx[v] for v in m) for m in lab.mis],
        "labelling": {
            "complete": bool(lab.complete),
            "budget_hit": bool(lab.budget_hit),
            "calls_feasible": int(lab.stats.calls_feasible),
            "calls_infeasible": int(lab.stats.calls_infeasible),
            "cache_hits": int(lab.stats.cache_hits),
            "dropped_false_mis": int(lab.dropped_false_mis),
            "certified": [bool(c) for c in lab.certified],
        },
    }
    timing = {"nlp_id": record["nlp_id"], "build_s": build_s, "solver_time_s": float(lab.stats.solver_time_s),
              "label_wall_s": float(lab.stats.wall_time_s)}
    return record, timing


def shard_name(split: str, k: int) -> str:
    return f"{split}-{k:05d}"


def n_shards(preset: Preset, split: str, limit: int | None = None) -> int:
    """Shards of ``split``; with ``limit``, only those needed for its first ``limit`` NLPs."""
    n = preset.split(split).n
    if limit is not None:
        n = min(n, int(limit))
    return (n + preset.shard_size - 1) // preset.shard_size


def n_limited(preset: Preset, split: str, limit: int | None) -> int:
    """NLPs of ``split`` in a dataset generated with ``limit``: whole shards, so always the same
    NLPs (and byte-identical shard files) as the first shards of the full preset."""
    return min(preset.split(split).n, n_shards(preset, split, limit) * preset.shard_size)


def _atomic_json(path: Path, obj) -> None:
    """Write a shard marker or ``config.json`` (sorted keys, 1-space indent) atomically."""
    write_text_atomic(path, json.dumps(obj, indent=1, sort_keys=True) + "\n")


def shard_done(out: Path, split: str, k: int) -> dict | None:
    """The marker of a finished shard whose files are present and intact, else None."""
    marker = marker_path(out, shard_name(split, k))
    if not marker.exists():
        return None
    try:
        info = json.loads(marker.read_text())
        for fname, sha in info["files"].items():
            p = out / SHARDS_DIR / fname
            if not p.exists() or sha256_file(p) != sha:
                return None
    except (OSError, ValueError, KeyError):
        return None
    return info


def run_shard(out: str, preset_name: str, split: str, k: int, seed: int) -> dict:
    """Generate, label and write shard ``k`` of ``split`` (skipped when already done)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from fnlp_bench.solve import limit_blas_threads  # lazy: after the line above (see make_record)

    limit_blas_threads()
    outp = Path(out)
    done = shard_done(outp, split, k)
    if done is not None:
        return done | {"skipped": True}
    preset = get_preset(preset_name)
    lo = k * preset.shard_size
    hi = min(preset.split(split).n, lo + preset.shard_size)
    records, timings = [], []
    t0 = time.perf_counter()
    for i in range(lo, hi):
        rec, tim = make_record(preset, split, i, seed)
        records.append(rec)
        timings.append(tim)
    # fault-injection hook for the crash tests: widen the window between labelling and writing
    time.sleep(float(os.environ.get("FNLP_BENCH_TEST_SHARD_DELAY", "0")))
    files = write_shard(records, outp / SHARDS_DIR, shard_name(split, k))  # {table/name.parquet: sha256}
    info = {"split": split, "shard": k, "indices": [lo, hi], "files": files, "timings": timings,
            "wall_s": time.perf_counter() - t0}
    marker = marker_path(outp, shard_name(split, k))
    marker.parent.mkdir(parents=True, exist_ok=True)
    _atomic_json(marker, info)
    return info | {"skipped": False}


def _config(preset: Preset, seed: int) -> dict:
    cfg = {"preset": preset.to_dict(), "seed": int(seed), "schema_version": SCHEMA_VERSION,
           "fnlp_bench_version": __version__}
    return json.loads(json.dumps(cfg))  # tuples -> lists: the form it has once read back from config.json


def _check_config(out: Path, cfg: dict) -> None:
    f = out / "config.json"
    if f.exists():
        try:
            old = json.loads(f.read_text())
        except ValueError:
            raise UserError(f"{f} is corrupted; delete {out} or use another --out") from None
        if old.get("preset", {}).get("name") != cfg["preset"]["name"] or old.get("seed") != cfg["seed"]:
            raise UserError(f"{out} holds a dataset of preset {old.get('preset', {}).get('name')} seed {old.get('seed')}; "
                            f"use another --out, or the same --preset and --seed to resume it")
        if old != cfg:
            raise UserError(f"{out} was generated with another configuration (schema or version changed); "
                            "use another --out")
    else:
        out.mkdir(parents=True, exist_ok=True)
        _atomic_json(f, cfg)


def shard_cost_rank(preset: Preset, split: str) -> int:
    """Expected relative cost of one shard of ``split``: the longest sequence times the entity count.

    Shards are handed to the workers in decreasing order of it (longest processing time first), so
    the last shards to finish are short ones and no worker idles long at the end: on ``quick-v4``,
    +Actions shards cost about 44 core-s, +Robots 14, +Blocks 11, Train 10 (measured 2026-12-14).
    The files do not depend on the order (each shard has its own seed).
    """
    sp = preset.split(split)
    return sp.length[1] * (sp.robots + sp.blocks + sp.obstacles)


def generate(preset_name: str, splits: Iterable[str], out: Path, seed: int = 0, workers: int = 1,
             scheduler: str | None = None, progress: Callable[[int, int], None] | None = None,
             limit: int | None = None, connect_timeout: float = CONNECT_TIMEOUT_S) -> dict:
    """Generate (or complete) ``splits`` of a preset into ``out``; returns the manifest.

    ``limit`` generates only the first ``limit`` NLPs of each split (rounded up to whole shards):
    a *prefix* of the preset, the same NLPs the full run makes first.  The manifest records it
    under ``partial``; a later run with a larger limit, or none, extends the same folder.
    ``connect_timeout``: seconds to wait for a ``scheduler`` address to answer and have a worker.
    """
    preset = get_preset(preset_name)
    splits = list(splits)
    for s in splits:
        preset.split(s)
    if limit is not None and int(limit) < 1:
        raise UserError(f"--limit must be at least 1 (got {limit})")
    out = Path(out)
    cfg = _config(preset, seed)
    if scheduler and scheduler != "local":
        scheduler = check_scheduler(scheduler, connect_timeout)  # before anything is written
    fresh = not out.exists()
    _check_config(out, cfg)
    tasks = [(str(out), preset.name, s, k, int(seed)) for s in splits for k in range(n_shards(preset, s, limit))]
    tasks.sort(key=lambda t: -shard_cost_rank(preset, t[2]))  # stable: shard order kept within a split
    total = len(tasks)
    done = 0
    if progress:
        progress(done, total)
    t0 = time.perf_counter()
    if scheduler:
        results = _run_dask(tasks, scheduler, workers, progress, out, fresh, connect_timeout)
    elif workers <= 1:
        results = []
        for t in tasks:
            results.append(run_shard(*t))
            done += 1
            if progress:
                progress(done, total)
    else:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        results = []
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
            futs = [ex.submit(run_shard, *t) for t in tasks]
            for f in as_completed(futs):
                results.append(f.result())
                done += 1
                if progress:
                    progress(done, total)
    wall = time.perf_counter() - t0
    return finalize(out, preset, seed, splits, results, wall, limit=limit)


def check_scheduler(address: str, timeout: float = CONNECT_TIMEOUT_S) -> str:
    """``tcp://HOST:PORT`` of a Dask scheduler that answers within ``timeout`` s and has a worker.

    Else a one-line :class:`UserError` (bad syntax, nothing listening, another kind of server,
    no worker); nothing is written.  A bare ``HOST:PORT`` means ``tcp://HOST:PORT``.
    """
    m = _ADDRESS.fullmatch(address.strip())
    if m is None or not 0 < int(m.group(2)) < 65536:
        raise UserError(f"--scheduler {address!r} is not a scheduler address; give tcp://HOST:PORT (what "
                        "'dask scheduler' prints; port 8786 by default) or 'local'")
    addr = f"tcp://{m.group(1)}:{int(m.group(2))}"
    try:
        reply = asyncio.run(_wait_for_worker(addr, timeout))
    except (asyncio.TimeoutError, OSError):  # distributed retries refused connections until its timeout
        raise UserError(f"no Dask scheduler answered at {addr} within {timeout:g} s; start one there with "
                        "'dask scheduler' (check host, port and firewall), or use --scheduler local") from None
    except Exception as e:  # noqa: BLE001 - another server's bytes make distributed fail in any way (MemoryError, ...)
        raise UserError(f"{addr} does not answer as a Dask scheduler (its reply is not Dask's protocol: "
                        f"{type(e).__name__}); is that the port 'dask scheduler' printed?") from None
    if reply is None:
        raise UserError(f"{addr} does not answer as a Dask scheduler; is that the port 'dask scheduler' printed?")
    if not reply:
        raise UserError(f"the Dask scheduler at {addr} has no worker after {timeout:g} s; start one on each "
                        f"host with 'dask worker {addr}'")
    return addr


async def _wait_for_worker(addr: str, timeout: float) -> dict | None:
    """The scheduler's worker table once it is not empty (``{}`` after ``timeout`` s); None: not a
    scheduler.  Every step is bounded: a server that accepts and never answers raises TimeoutError."""
    from distributed.comm import connect  # lazy: the optional [cluster] extra

    comm = await asyncio.wait_for(connect(addr, timeout=timeout), timeout)
    try:
        deadline = time.monotonic() + timeout
        while True:
            await asyncio.wait_for(comm.write({"op": "identity", "reply": True}), timeout)
            reply = await asyncio.wait_for(comm.read(), timeout)
            if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
                return None
            if reply.get("workers") or time.monotonic() > deadline:
                return dict(reply.get("workers") or {})
            await asyncio.sleep(0.2)
    finally:
        comm.abort()


def host_env() -> dict[str, str]:
    """What must be the same on every host for byte-identical files: the manifest's
    :func:`~fnlp_bench.data.manifest.writer_versions`, Python, SciPy and the BLAS (library,
    version, CPU kernel).  Thread counts are not here: :func:`run_shard` pins BLAS to one thread."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    # lazy: loads SciPy, and so the BLAS that threadpoolctl reports, after the line above (see make_record)
    from fnlp_bench.solve import limit_blas_threads  # noqa: F401
    from threadpoolctl import threadpool_info  # lazy: as above

    blas = sorted({f"{d.get('internal_api')} {d.get('version')} {d.get('architecture')}"
                   for d in threadpool_info() if d.get("user_api") == "blas"})
    return writer_versions() | {"python": platform.python_version(), "scipy": metadata.version("scipy"),
                                "blas": ", ".join(blas)}


def _worker_view(out: str) -> dict:
    """Run on each Dask worker: its host, :func:`host_env`, and whether it sees and can write ``out``."""
    cfg = Path(out) / "config.json"
    return {"host": socket.gethostname(), "env": host_env(),
            "config": sha256_file(cfg) if cfg.is_file() else None, "writable": os.access(out, os.W_OK)}


def check_workers(views: dict[str, dict], out: Path, env: dict[str, str]) -> None:
    """``UserError`` unless every worker (``{address: _worker_view(out)}``) sees this ``out`` and has ``env``."""
    want = sha256_file(out / "config.json")
    for addr, v in sorted(views.items()):
        where = f"worker {addr} on {v.get('host')}"
        if v.get("config") != want:
            raise UserError(f"{where} does not see {out / 'config.json'}; --out must be a folder on a filesystem "
                            "shared by every worker, at the same absolute path on every host")
        if not v.get("writable"):
            raise UserError(f"{where} cannot write to {out}; make it writable for the user running 'dask worker'")
        diff = [f"{k} {v['env'].get(k)} (here {env[k]})" for k in sorted(env) if v["env"].get(k) != env[k]]
        if diff:
            raise UserError(f"{where} has {'; '.join(diff)}: files would not be byte-identical; install the "
                            "same versions on every host (docs/cluster.md)")


def _discard(out: Path) -> None:
    """Remove the ``config.json`` (and the folder) this run created before any shard was written."""
    (out / "config.json").unlink(missing_ok=True)
    try:
        out.rmdir()
    except OSError:
        pass


def _run_dask(tasks, scheduler: str, workers: int, progress, out: Path, fresh: bool,
              connect_timeout: float = CONNECT_TIMEOUT_S) -> list[dict]:
    """Run the shard tasks on Dask (``scheduler``: ``local`` or an address :func:`check_scheduler` passed)."""
    try:
        from dask.distributed import (  # lazy: the optional [cluster] extra
            Client, KilledWorker, LocalCluster, as_completed as das_completed,
        )
    except ImportError:
        raise UserError("--scheduler needs Dask distributed: pip install 'fnlp-bench[cluster]'") from None
    out = out.resolve()  # the workers' working folders are not ours
    tasks = [(str(out), *t[1:]) for t in tasks]
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=connect_timeout)
        except Exception as e:  # noqa: BLE001 - it answered check_scheduler a moment ago
            if fresh:
                _discard(out)
            raise UserError(f"lost the Dask scheduler at {scheduler} ({type(e).__name__}: {e}); rerun") from None
    try:
        try:
            check_workers(client.run(_worker_view, str(out)), out, host_env())
        except UserError:
            if fresh:
                _discard(out)
            raise
        futs = [client.submit(run_shard, *t, pure=False) for t in tasks]
        results = []
        for i, f in enumerate(das_completed(futs), start=1):
            try:
                results.append(f.result())
            except KilledWorker as e:
                raise UserError(f"Dask gave up on a shard whose workers kept dying ({e}); the shards already "
                                "written are kept: rerun the same command to compute only the rest") from None
            if progress:
                progress(i, len(tasks))
        return results
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def finalize(out: Path, preset: Preset, seed: int, splits: list[str], results: list[dict], wall_s: float,
             limit: int | None = None) -> dict:
    """Write the per-split HDF5 caches, the dataset card and the manifest (after every shard is done).

    Splits generated by earlier runs into ``out`` stay in the manifest with the count they had;
    the splits of this run get ``n_limited(preset, split, limit)`` NLPs.  Shard files of a split
    beyond that count (from an earlier run with a larger limit) are refused, since every reader
    takes all shards of the folder.
    """
    with writing(out):  # the folder does not match the old manifest (if any) until the new one is written
        return _finalize(out, preset, seed, splits, results, wall_s, limit)


def _finalize(out: Path, preset: Preset, seed: int, splits: list[str], results: list[dict], wall_s: float,
              limit: int | None) -> dict:
    files: dict[str, str] = {}
    counts: dict[str, int] = {}
    wanted = {s: n_limited(preset, s, limit) for s in splits}
    old = out / "manifest.json"
    if old.exists():  # splits generated by earlier runs stay in the manifest
        try:
            for s, n in json.loads(old.read_text()).get("counts", {}).items():
                wanted.setdefault(s, int(n))
        except (ValueError, AttributeError, TypeError):
            pass
    present = list_shards(out)
    for s in sorted(wanted):
        k_max = n_shards(preset, s, wanted[s])
        extra = [p for p in present if p.startswith(f"shards/{s}-") and int(p.rsplit("-", 1)[1]) >= k_max]
        if extra:
            raise UserError(f"{out} holds {len(extra)} shard(s) of {s} beyond its first {wanted[s]} NLPs "
                            f"(e.g. {extra[0]}); rerun with a larger --limit (or none), or use another --out")
        for k in range(k_max):
            info = shard_done(out, s, k)
            if info is None:
                raise UserError(f"shard {shard_name(s, k)} in {out} is missing or corrupted; rerun "
                                "fnlp-bench generate with the same arguments to complete it")
            for f, sha in info["files"].items():
                files[f"{SHARDS_DIR}/{f}"] = sha
        h5 = out / f"{s}.h5"
        write_hdf5_cache(out / SHARDS_DIR, h5, split=s)
        files[h5.name] = sha256_file(h5)
        counts[s] = wanted[s]
    timings = [t for r in results for t in r.get("timings", [])]
    stats = dataset_statistics(out, splits=sorted(wanted))
    stats["generation"] = {
        "wall_s_this_run": wall_s,
        "nlps_labelled_this_run": sum(len(r.get("timings", [])) for r in results if not r.get("skipped")),
        "median_label_wall_s": float(np.median([t["label_wall_s"] for t in timings])) if timings else None,
    }
    partial = {s: {"nlps": wanted[s], "of": preset.split(s).n} for s in sorted(wanted)
               if wanted[s] < preset.split(s).n}
    rows: dict[str, dict[str, int]] = {}
    for f in files:  # per table and split, the rows of its (verified) shard files
        if f.startswith(f"{SHARDS_DIR}/"):
            t, name = f.split("/")[1:3]
            s = name.rsplit("-", 1)[0]
            rows.setdefault(t, {}).setdefault(s, 0)
            rows[t][s] += pq.ParquetFile(out / f).metadata.num_rows
    write_text_atomic(out / CARD_NAME, card_text(sorted(wanted), rows))
    return write_manifest(out, _config(preset, seed), files, counts, stats, partial=partial or None)


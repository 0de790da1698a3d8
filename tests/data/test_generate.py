"""Dataset generation: determinism, resumption after kill -9, Dask, presets, bad input."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fnlp_bench.errors import UserError
from fnlp_bench.data import (
    PRESETS, SPLITS, dataset_checksum, generate, get_preset, instance_seed, iter_records, make_record, n_shards,
    sha256_file, shard_done,
)

SPLIT = "train"  # tiny train: 6 NLPs in 2 shards of 3


def _data_shas(out: Path) -> dict[str, str]:
    man = json.loads((out / "manifest.json").read_text())
    return dict(man["files"])


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref")
    generate("tiny", [SPLIT], out, seed=0, workers=1)
    return out


def test_registry_is_consistent():
    for name, p in PRESETS.items():
        # presets made before the held-out test split keep their four splits
        assert p.name == name and set(SPLITS) - {"test"} <= set(p.splits) <= set(SPLITS)
        assert 0 < p.n_val() < p.splits["train"].n
    assert get_preset("quick").name == "quick-v7" and "test" not in PRESETS["quick-v5"].splits
    assert SPLITS.index("test") == 4  # appended: the older splits' instance seeds do not move
    assert "grasp_modes" not in PRESETS["quick-v5"].to_dict()["splits"]["train"]  # the old draw: left out
    assert PRESETS["quick-v6"].splits["train"].grasp_mix() == {"pick": {"top": 1.0, "flip": 1.0},
                                                               "handover": {"top": 1.0, "side": 1.0, "side-flip": 1.0}}
    assert get_preset("paper").splits["train"].n == 4800
    assert get_preset("paper").splits["actions"].length == (8, 10)
    assert get_preset("quick").splits["robots"].robots == 3
    assert get_preset("quick").splits["blocks"].blocks == 5
    with pytest.raises(UserError, match="did you mean 'quick'"):
        get_preset("quik")
    # the robot layout is part of a preset's config only where it is not the default, so the
    # config.json of datasets generated before the field existed still match on resume
    assert "robot_layout" not in PRESETS["quick-v2"].to_dict()["splits"]["train"]
    assert {s["robot_layout"] for s in PRESETS["quick-randrobots-v1"].to_dict()["splits"].values()} == {"random"}


def test_instance_seeds_distinct_and_stable():
    seeds = {instance_seed(0, s, i) for s in SPLITS for i in range(200)}
    assert len(seeds) == 200 * len(SPLITS)
    assert instance_seed(0, "train", 3) == instance_seed(0, "train", 3)
    assert instance_seed(0, "train", 3) != instance_seed(1, "train", 3)


def test_manifest_and_records(reference):
    man = json.loads((reference / "manifest.json").read_text())
    assert man["counts"] == {SPLIT: 6}
    assert (reference / f"{SPLIT}.h5").exists()
    for k in range(n_shards(get_preset("tiny"), SPLIT)):
        assert shard_done(reference, SPLIT, k) is not None
    recs = list(iter_records(reference, SPLIT))
    assert [r["index"] for r in recs] == list(range(6))
    for r in recs:
        y = np.asarray(r["y"])
        in_mis = {i for m in r["mis"] for i in m}
        assert set(np.nonzero(y == 0)[0].tolist()) == in_mis
        if r["feasible"]:
            assert not r["mis"] and y.min() == 1


def test_same_seed_same_bytes_across_worker_counts(reference, tmp_path):
    out = tmp_path / "w2"
    generate("tiny", [SPLIT], out, seed=0, workers=2)
    assert _data_shas(out) == _data_shas(reference)
    # the manifests differ (measured times), the dataset checksum does not
    assert sha256_file(out / "manifest.json") != sha256_file(reference / "manifest.json")
    assert dataset_checksum(out) == dataset_checksum(reference)
    assert len(dataset_checksum(out)) == 64


def test_dask_local_cluster_same_bytes(reference, tmp_path):
    pytest.importorskip("dask.distributed")
    out = tmp_path / "dask"
    generate("tiny", [SPLIT], out, seed=0, workers=2, scheduler="local")
    assert _data_shas(out) == _data_shas(reference)


def test_kill_9_then_resume_gives_same_dataset(reference, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "fnlp_bench.cli", "generate", "--preset", "tiny", "--split", SPLIT,
           "--out", str(out), "--seed", "0", "--workers", "1", "--no-progress"]
    env = dict(os.environ, FNLP_BENCH_TEST_SHARD_DELAY="3")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    # kill -9 after the first shard is written, while the second one is in flight
    deadline = time.time() + 120
    while time.time() < deadline and shard_done(out, SPLIT, 0) is None:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert shard_done(out, SPLIT, 0) is not None
    assert shard_done(out, SPLIT, 1) is None
    assert not (out / "manifest.json").exists()  # nothing looks complete
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert _data_shas(out) == _data_shas(reference)


def test_crash_between_shards_resumes_only_missing_work(reference, tmp_path):
    out = tmp_path / "partial"
    shutil.copytree(reference, out)
    # the state a crash after shard 0 leaves: shard 1's marker and the manifest never written,
    # and a half-written temporary file lying around
    (out / "manifest.json").unlink()
    (out / "progress" / "train-00001.done.json").unlink()
    (out / "shards" / "nlps" / ".train-00001.parquet.tmp-1").write_bytes(b"partial")
    man = generate("tiny", [SPLIT], out, seed=0, workers=1)
    assert man["statistics"]["generation"]["nlps_labelled_this_run"] == 3  # only shard 1 redone
    assert _data_shas(out) == _data_shas(reference)


def test_limit_is_a_prefix_of_the_full_dataset_and_extends_in_place(reference, tmp_path):
    out = tmp_path / "lim"
    man = generate("tiny", [SPLIT], out, seed=0, workers=1, limit=2)  # rounded up to one shard of 3
    assert man["counts"] == {SPLIT: 3}
    assert man["partial"] == {SPLIT: {"nlps": 3, "of": 6}}
    ref = _data_shas(reference)
    shard0 = {f: h for f, h in _data_shas(out).items() if re.fullmatch(r"shards/[a-z]+/train-00000\.parquet", f)}
    assert shard0 and all(ref[f] == h for f, h in shard0.items())  # same bytes as the full run's
    assert [r["nlp_id"] for r in iter_records(out, SPLIT)] == [f"train-{i:06d}" for i in range(3)]
    from fnlp_bench.learn.sources import _n_val  # lazy: a later stage, loads torch

    assert _n_val(out, 3) == 1  # the preset's val_fraction (0.34) of the 3 NLPs present, not of 6
    # shards beyond a smaller limit would be read by every loader: refused, nothing rewritten
    man = generate("tiny", [SPLIT], out, seed=0, workers=1)  # extend to the whole split
    assert "partial" not in man and man["counts"] == {SPLIT: 6}
    assert man["statistics"]["generation"]["nlps_labelled_this_run"] == 3
    assert _data_shas(out) == ref
    before = (out / "manifest.json").read_bytes()
    with pytest.raises(UserError, match="beyond its first 3 NLPs"):
        generate("tiny", [SPLIT], out, seed=0, workers=1, limit=3)
    assert (out / "manifest.json").read_bytes() == before
    with pytest.raises(UserError, match="at least 1"):
        generate("tiny", [SPLIT], out, seed=0, workers=1, limit=0)


def test_other_seed_other_data(reference, tmp_path):
    out = tmp_path / "s1"
    generate("tiny", [SPLIT], out, seed=1, workers=1)
    assert _data_shas(out) != _data_shas(reference)


def test_mismatched_config_is_refused(reference):
    with pytest.raises(UserError, match="seed 0"):
        generate("tiny", [SPLIT], reference, seed=5, workers=1)


def test_cli_errors_exit_2(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "fnlp_bench.cli", *args], capture_output=True, text=True)

    r = run("generate", "--preset", "nope", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "unknown preset 'nope'" in r.stderr and "Traceback" not in r.stderr
    r = run("info", str(tmp_path / "missing"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("mine")
    r = run("bench", "generate", "--preset", "tiny", "--out", str(busy))
    assert r.returncode == 2 and "not empty" in r.stderr and "Traceback" not in r.stderr
    assert [p.name for p in busy.iterdir()] == ["keep.txt"]  # nothing written


def test_labels_of_a_released_preset_are_unchanged():
    """Labelling regression guard: five quick-v2 Train NLPs relabelled by today's code must match
    the released quick-v2 data (the dataset behind ``leaderboard/quick-v2``) in verdict, MIS and
    labelling cost.  If this fails, a code change altered what an existing preset generates:
    give the change new preset versions (``fnlp_bench/presets.py``) instead of editing old ones.
    (Exact solver numerics are platform-dependent; the reference was made on the CI machine.)"""
    ref = json.loads((Path(__file__).parents[1] / "fixtures" / "quick-v2-train-labels.json").read_text())
    preset = get_preset(ref["preset"])
    assert any(not r["feasible"] for r in ref["nlps"]) and any(len(r["mis"]) > 1 for r in ref["nlps"])
    for r in ref["nlps"]:
        rec, _ = make_record(preset, ref["split"], r["index"], ref["seed"])
        got = {k: rec["labelling"][k] for k in r["labelling"]}
        assert (rec["feasible"], rec["mis"], got) == (r["feasible"], r["mis"], r["labelling"]), rec["nlp_id"]


@pytest.mark.parametrize("old, new", [("quick-v2", "quick-v3"), ("quick-v3", "quick-v4"), ("quick-v4", "quick-v5")])
def test_quick_versions_repeat_each_other_where_they_overlap(old, new):
    """quick-v3 only enlarges quick-v2's test splits, quick-v4 quick-v3's Train split, quick-v5 changes
    only quick-v4's +Actions rule: an NLP index
    present in both is the same record (seeds depend on (seed, split, index) only, and the recipes
    agree)."""
    for split in ("train", "robots"):
        a, _ = make_record(get_preset(old), split, 1, 0)
        b, _ = make_record(get_preset(new), split, 1, 0)
        assert a["scene_json"] == b["scene_json"] and a["mis"] == b["mis"] and a["labelling"] == b["labelling"]
        assert np.array_equal(a["features"], b["features"])
    assert get_preset("quick-v4").splits["train"].n == 480 and get_preset("quick-v4").n_val() == 96


def test_bench_generate_counts_the_prefix_and_projects_the_preset(reference, tmp_path):
    from fnlp_bench.bench.speed import bench_generate  # lazy: a later stage

    out = tmp_path / "bench"
    r = bench_generate("tiny", limit=2, workers=1, splits=[SPLIT], out=out)
    s = r["splits"][SPLIT]
    assert s["nlps"] == 3 and s["preset_nlps"] == 6  # one whole shard of 3
    done = json.loads((out / "progress" / "train-00000.done.json").read_text())
    assert s["core_s"] == pytest.approx(done["wall_s"])
    assert s["core_s_per_nlp"] == pytest.approx(done["wall_s"] / 3)
    assert r["projection"]["core_s"] == pytest.approx(6 * s["core_s_per_nlp"])
    assert r["projection"]["wall_h_ideal"] == pytest.approx(r["projection"]["core_s"] / 3600)
    # the data are the preset's first shard, byte for byte
    ref = _data_shas(reference)
    assert all(ref[f] == h for f, h in _data_shas(out).items() if f.startswith("shards/"))
    with pytest.raises(UserError, match="not empty"):
        bench_generate("tiny", limit=2, workers=1, splits=[SPLIT], out=out)

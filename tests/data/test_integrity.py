"""Integrity everywhere a dataset is read (#21): the corruption matrix (flip, truncate, delete, add,
swap, another split's shard under a train name, manifest edits) x (validate, info, the train
loader, evaluate), each refused with a one-line error naming the file; and the per-table layout
read as it is by pandas and DuckDB (#18)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fnlp_bench.data import (
    TABLES, dataset_checksum, generate, load_manifest, sha256_file, validate, verify_dataset,
)
from fnlp_bench.errors import UserError

SPLITS_USED = ["train", "blocks"]


@pytest.fixture(scope="session")
def tiny(tmp_path_factory) -> Path:
    """``tiny``'s train (2 shards) and blocks (1 shard) splits, generated once per session."""
    out = tmp_path_factory.mktemp("integrity") / "tiny"
    generate("tiny", SPLITS_USED, out, seed=0, workers=1)
    return out


def _flip(p: Path) -> None:
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0xFF
    p.write_bytes(bytes(b))


def _edit_manifest(d: Path, fn) -> None:
    m = d / "manifest.json"
    doc = json.loads(m.read_text())
    fn(doc)
    m.write_text(json.dumps(doc))


def _other_split_under_train_name(d: Path) -> str:
    """blocks-00000 copied over train-00001, and the manifest's sha256s updated to match it."""
    def fix(doc):
        for t in TABLES:
            doc["files"][f"shards/{t}/train-00001.parquet"] = sha256_file(d / "shards" / t / "train-00001.parquet")
    for t in TABLES:
        shutil.copyfile(d / "shards" / t / "blocks-00000.parquet", d / "shards" / t / "train-00001.parquet")
    _edit_manifest(d, fix)
    return "shards/nlps/train-00001.parquet"


def _extra_listed_shard(d: Path) -> str:
    """train-00001 copied to train-00002 and listed with its sha256, counts left alone."""
    for t in TABLES:
        shutil.copyfile(d / "shards" / t / "train-00001.parquet", d / "shards" / t / "train-00002.parquet")
    _edit_manifest(d, lambda doc: doc["files"].update(
        {f"shards/{t}/train-00002.parquet": sha256_file(d / "shards" / t / "train-00002.parquet") for t in TABLES}))
    return "manifest.json"


def _swap(d: Path) -> str:
    a, b = d / "shards" / "variables" / "train-00000.parquet", d / "shards" / "variables" / "train-00001.parquet"
    tmp = a.with_name("x")
    a.rename(tmp)
    b.rename(a)
    tmp.rename(b)
    return "shards/variables/train-00000.parquet"


def _replace_shards_by_file(d: Path) -> str:
    shutil.rmtree(d / "shards")
    (d / "shards").write_text("not a folder")
    return "shards/"


CASES = {
    "flip-parquet": lambda d: _flip(d / "shards/variables/train-00000.parquet") or "shards/variables/train-00000.parquet",
    "flip-h5": lambda d: _flip(d / "train.h5") or "train.h5",
    "truncate": lambda d: (d / "shards/mis/train-00001.parquet").write_bytes(
        (d / "shards/mis/train-00001.parquet").read_bytes()[:100]) and "shards/mis/train-00001.parquet",
    "delete": lambda d: (d / "shards/constraints/train-00001.parquet").unlink() or "shards/constraints/train-00001.parquet",
    "delete-h5": lambda d: (d / "blocks.h5").unlink() or "blocks.h5",
    "stray-copy": lambda d: shutil.copyfile(d / "shards/nlps/train-00000.parquet",
                                            d / "shards/nlps/train-00000 (copy).parquet") and "train-00000 (copy).parquet",
    "stray-h5": lambda d: shutil.copyfile(d / "blocks.h5", d / "old.h5") and "old.h5",
    "swap-shards": _swap,
    "other-split-as-train": _other_split_under_train_name,
    "extra-listed-shard": _extra_listed_shard,
    "shards-is-a-file": _replace_shards_by_file,
    "edit-counts": lambda d: _edit_manifest(d, lambda doc: doc["counts"].update(train=5)) or "manifest.json",
    "remove-files-entry": lambda d: _edit_manifest(
        d, lambda doc: doc["files"].pop("shards/mis/train-00001.parquet")) or "shards/mis/train-00001.parquet",
    "empty-files": lambda d: _edit_manifest(d, lambda doc: doc.update(files={})) or "manifest.json",
    "no-counts": lambda d: _edit_manifest(d, lambda doc: doc.pop("counts")) or "manifest.json",
    "no-config": lambda d: _edit_manifest(d, lambda doc: doc.pop("config")) or "manifest.json",
}


def _validate(d: Path) -> None:
    validate(d, sample=0)


def _info(d: Path) -> None:
    from fnlp_bench.cli import app  # lazy: a later stage (the CLI's one error handler)

    r = CliRunner().invoke(app, ["info", str(d)])
    if r.exit_code == 0:
        return
    assert r.exit_code == 2, r.output
    raise UserError(r.output.strip().splitlines()[-1])


def _train_loader(d: Path) -> None:
    from fnlp_bench.learn import default_config  # lazy: a later stage
    from fnlp_bench.learn.sources import load_source  # lazy: as above

    load_source(default_config("gnn"), d, "train")


def _mlp_loader(d: Path) -> None:
    from fnlp_bench.learn import default_config  # lazy: a later stage
    from fnlp_bench.learn.sources import load_source  # lazy: as above

    load_source(default_config("mlp"), d, "train")


def _evaluate(d: Path) -> None:
    from fnlp_bench.bench.evaluator import Evaluator, evaluate_run  # lazy: a later stage

    try:
        evaluate_run(d / "no-such-run", d)
    except UserError as e:  # a good dataset gets as far as the (absent) run
        if "no-such-run" not in str(e):
            raise
    Evaluator().evaluate_split(d, "train", {})


READERS = {"validate": _validate, "info": _info, "train": _train_loader, "train-mlp": _mlp_loader,
           "evaluate": _evaluate}


@pytest.mark.parametrize("case", sorted(CASES))
def test_corruption_is_refused_by_every_reader_naming_the_file(tiny, tmp_path, case):
    d = tmp_path / "copy"
    shutil.copytree(tiny, d)
    named = CASES[case](d)
    for reader, fn in READERS.items():
        with pytest.raises(UserError) as e:
            fn(d)
        msg = str(e.value)
        assert "\n" not in msg and named in msg, (reader, msg)
        assert any(w in msg for w in ("generate", "delete", "restore")), (reader, msg)  # says the fix


def test_a_good_copy_passes_and_its_checksum_is_the_contents(tiny, tmp_path):
    d = tmp_path / "copy"
    shutil.copytree(tiny, d)
    assert set(verify_dataset(d)) == set(load_manifest(d)["files"])
    validate(d, sample=0)
    _train_loader(d)
    _mlp_loader(d)
    good = dataset_checksum(d)
    assert good == dataset_checksum(tiny)
    _flip(d / "shards/variables/train-00000.parquet")  # a corrupted copy never reports the original's checksum
    with pytest.raises(UserError, match="train-00000.parquet is corrupted"):
        dataset_checksum(d)


def test_evaluate_of_a_shards_file_is_refused_not_empty(tiny, tmp_path):
    from fnlp_bench.cli import app  # lazy: a later stage

    d = tmp_path / "copy"
    shutil.copytree(tiny, d)
    _replace_shards_by_file(d)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.pt").write_bytes(b"")  # the data are checked before the run is read
    r = CliRunner().invoke(app, ["evaluate", "--run", str(tmp_path / "run"), "--data", str(d)])
    assert r.exit_code == 2 and "shards/" in r.output and "missing" in r.output, r.output


def test_each_table_folder_reads_as_it_is_with_pandas_and_duckdb(tiny):
    """#18: pd.read_parquet(DIR/shards/<table>) and DuckDB over shards/<table>/*.parquet give that table
    only, every split's rows; the card maps each table to its files."""
    pd = pytest.importorskip("pandas")
    duckdb = pytest.importorskip("duckdb")
    from fnlp_bench.data import read_split

    want = {t: sum(read_split(tiny, s)[t].num_rows for s in SPLITS_USED) for t in TABLES}
    assert all(want.values()) and len(set(want.values())) == len(TABLES)  # distinct counts: mixing would show
    cols = {t: set(read_split(tiny, "train")[t].column_names) for t in TABLES}
    for t in TABLES:
        df = pd.read_parquet(tiny / "shards" / t)
        assert len(df) == want[t] and set(df.columns) == cols[t], t
        rel = duckdb.sql(f"SELECT * FROM read_parquet('{tiny}/shards/{t}/*.parquet')")
        assert len(rel.fetchall()) == want[t] and set(rel.columns) == cols[t], t
    n = duckdb.sql(f"SELECT split, count(*) FROM '{tiny}/shards/nlps/*.parquet' GROUP BY split ORDER BY split").fetchall()
    assert n == [(s, load_manifest(tiny)["counts"][s]) for s in sorted(SPLITS_USED)]
    card = (tiny / "README.md").read_text()
    assert card.startswith("---\nconfigs:\n")
    for t in TABLES:
        assert f"- config_name: {t}" in card
        for s in SPLITS_USED:  # a split without rows of a table is left out of that table's config
            listed = f"  - split: {s}\n    path: shards/{t}/{s}-*.parquet" in card
            assert listed == bool(read_split(tiny, s)[t].num_rows), (t, s)


def test_hugging_face_datasets_loads_every_table_through_the_card(tiny, tmp_path, monkeypatch):
    """#18: ``datasets.load_dataset(DIR, TABLE)`` reads each table, split by split, with the pandas
    row counts, including the empty shard files that broke it before the card set ``batch_size``."""
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    datasets = pytest.importorskip("datasets")
    import pyarrow.parquet as pq

    from fnlp_bench.data import read_split

    d = tmp_path / "copy"  # the loader may leave lock files: keep the shared fixture clean
    shutil.copytree(tiny, d)
    empty = [p for p in (d / "shards").rglob("*.parquet") if pq.ParquetFile(p).metadata.num_rows == 0]
    assert empty, "the fixture should hold an empty shard file (a shard without MIS)"
    for t in TABLES:
        ds = datasets.load_dataset(str(d), t, cache_dir=str(tmp_path / "hf"))
        want = {s: read_split(tiny, s)[t].num_rows for s in SPLITS_USED}
        assert {s: ds[s].num_rows for s in ds} == {s: n for s, n in want.items() if n}, t  # no empty split
        assert set(ds[SPLITS_USED[0]].column_names) == set(read_split(tiny, SPLITS_USED[0])[t].column_names)

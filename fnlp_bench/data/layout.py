"""The file layout of a dataset folder (``docs/dataset.md``): where each table's shard files, the
generator's progress markers, the HDF5 caches and the dataset card live, and which names are not
data (so the integrity check knows what a stray file is).

::

    DIR/manifest.json  config.json  README.md  {split}.h5
    DIR/shards/{table}/{split}-{k:05d}.parquet      # table in TABLES: one folder per table
    DIR/progress/{split}-{k:05d}.done.json          # generator markers (not data)

Readers also accept the four table folders directly in ``DIR`` (a bare shard root, as
:func:`fnlp_bench.data.parquet.write_shard` writes it into any folder).
"""

from __future__ import annotations

from pathlib import Path

from fnlp_bench.errors import UserError
from fnlp_bench.data.schema import SCHEMA_VERSION, TABLES

SHARDS_DIR = "shards"
#: the folders a reader looks for table folders in, relative to the dataset folder
SHARD_ROOTS = ("", SHARDS_DIR)
PROGRESS_DIR = "progress"
CARD_NAME = "README.md"
CONFIG_NAME = "config.json"
#: files beside the data that the manifest does not list (the manifest itself is MANIFEST_NAME)
NON_DATA_FILES = (CONFIG_NAME, CARD_NAME)
DATA_SUFFIXES = (".parquet", ".h5", ".hdf5")
#: the last schema version with one flat shards/ folder ({shard}.{table}.parquet)
FLAT_LAYOUT_VERSION = 1


def shard_files(shard_name: str) -> dict[str, str]:
    """``{table: path relative to the shard root}`` of a shard: ``{table}/{shard_name}.parquet``."""
    return {t: f"{t}/{shard_name}.parquet" for t in TABLES}


def shard_paths(directory: Path, shard: str) -> dict[str, Path]:
    """``{table: file}`` of a shard id as :func:`fnlp_bench.data.parquet.list_shards` returns it
    (``"shards/train-00000"`` or, in a bare shard root, ``"train-00000"``)."""
    p = Path(shard)
    root = directory / p.parent
    return {t: root / f for t, f in shard_files(p.name).items()}


def marker_path(directory: Path, shard_name: str) -> Path:
    """The generator's ``.done.json`` marker of a shard (outside the table folders)."""
    return directory / PROGRESS_DIR / f"{Path(shard_name).name}.done.json"


def flat_layout_message(directory: Path, example: Path) -> str:
    """The one-line error for a folder in the flat layout of schema version 1."""
    return (f"{directory} uses the flat shards/ layout of dataset schema version {FLAT_LAYOUT_VERSION} "
            f"(e.g. {example}); this fnlp-bench reads version {SCHEMA_VERSION} (one folder per table): "
            f"regenerate it with this fnlp-bench (fnlp-bench generate), or read it with an fnlp-bench "
            f"that reads schema version {FLAT_LAYOUT_VERSION}")


def check_not_flat(directory: Path) -> None:
    """``UserError`` if ``directory`` (or its ``shards/``) holds shard files of the old flat layout."""
    for sub in SHARD_ROOTS:
        root = directory / sub if sub else directory
        if root.is_dir():
            old = next((p for p in sorted(root.glob("*.nlps.parquet")) if not p.name.startswith(".")), None)
            if old is not None:
                raise UserError(flat_layout_message(directory, old))


#: rows per batch Hugging Face ``datasets`` reads (its default, the first row group's size, is 0 for
#: an empty shard file, e.g. a shard with no MIS, and ``load_dataset`` then fails)
CARD_BATCH_SIZE = 4096


def card_text(splits: list[str], rows: dict[str, dict[str, int]] | None = None) -> str:
    """The dataset card ``README.md`` of a generated folder: a Hugging Face ``configs:`` header
    mapping each table to its files, split by split, so ``datasets.load_dataset(DIR, TABLE)``
    reads one table (``load_dataset("parquet", data_dir=...)`` does not read the card: it mixes the
    tables of ``DIR``, and in ``DIR/shards/TABLE`` it keeps only the files named train/test).
    ``rows[table][split]``: row counts; a split with no row of a table is left out of that table's
    config (``datasets`` refuses an empty split)."""
    lines = ["---", "configs:"]
    for t in TABLES:
        lines.append(f"- config_name: {t}")
        if t == TABLES[0]:
            lines.append("  default: true")
        lines.append(f"  batch_size: {CARD_BATCH_SIZE}")
        lines.append("  data_files:")
        for s in splits:
            if rows is None or rows.get(t, {}).get(s, 1):
                lines += [f"  - split: {s}", f"    path: {SHARDS_DIR}/{t}/{s}-*.parquet"]
    lines += ["---", "",
              "# fnlp-bench dataset", "",
              "Written by `fnlp-bench generate`; format: `docs/dataset.md` of fnlp-bench "
              f"(schema version {SCHEMA_VERSION}).  One folder per table under `{SHARDS_DIR}/` "
              f"({', '.join(TABLES)}), one Parquet file per shard; the join key is `nlp_id`.", ""]
    return "\n".join(lines)

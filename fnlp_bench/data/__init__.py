"""Datasets of labelled Factored NLPs: the preset and split registry (:mod:`~fnlp_bench.data.presets`),
their generation, sharded and resumable (:mod:`~fnlp_bench.data.generate`), and the files they are
stored in: the schema of a record (:mod:`~fnlp_bench.data.schema`), Parquet shards
(:mod:`~fnlp_bench.data.parquet`), the packed HDF5 training cache (:mod:`~fnlp_bench.data.hdf5`), the
folder layout (:mod:`~fnlp_bench.data.layout`), the manifest and the integrity check every reader runs
(:mod:`~fnlp_bench.data.manifest`), summary statistics
(:mod:`~fnlp_bench.data.stats`), the atomic writer and checksum every writer uses
(:mod:`~fnlp_bench.data.io`), re-certification of stored labels (:mod:`~fnlp_bench.data.validate`)
and schema-valid fake records for tests (:mod:`~fnlp_bench.data.fake`).  File layout and schema:
``docs/dataset.md``.
"""

from fnlp_bench.data.fake import make_fake_records
from fnlp_bench.data.generate import (
    CONNECT_TIMEOUT_S, check_scheduler, check_workers, finalize, generate, host_env, instance_seed, make_record,
    n_limited, nlp_fields, n_shards, run_shard, shard_done, shard_name,
)
from fnlp_bench.data.hdf5 import write_hdf5_cache
from fnlp_bench.data.io import commit, sha256_file, temp_path, write_text_atomic
from fnlp_bench.data.layout import CARD_NAME, PROGRESS_DIR, SHARDS_DIR, marker_path, shard_files, shard_paths
from fnlp_bench.data.manifest import (
    MANIFEST_NAME, dataset_checksum, dataset_preset, guard, load_manifest, verify, verify_dataset, write_manifest,
    writer_versions,
)
from fnlp_bench.data.parquet import (
    PARQUET_OPTIONS, dataset_splits, iter_records, list_shards, read_split, records_to_tables, write_shard,
)
from fnlp_bench.data.presets import ALIASES, PRESETS, SPLIT_TITLES, SPLITS, Preset, SplitSpec, get_preset
from fnlp_bench.data.schema import SCHEMA_VERSION, SCHEMAS, TABLES, VARIABLE_KINDS, validate_record
from fnlp_bench.data.stats import MIS_KINDS, dataset_statistics, mis_kind
from fnlp_bench.data.validate import validate

__all__ = [
    # presets
    "SPLITS", "SPLIT_TITLES", "PRESETS", "ALIASES", "Preset", "SplitSpec", "get_preset",
    # generation and validation
    "generate", "finalize", "make_record", "nlp_fields", "instance_seed", "run_shard", "shard_done", "shard_name", "n_shards",
    "n_limited", "validate",
    # generation on a Dask cluster (docs/cluster.md)
    "CONNECT_TIMEOUT_S", "check_scheduler", "check_workers", "host_env",
    # schema
    "SCHEMA_VERSION", "SCHEMAS", "TABLES", "VARIABLE_KINDS", "validate_record",
    # Parquet shards
    "PARQUET_OPTIONS", "write_shard", "records_to_tables", "shard_files", "list_shards", "dataset_splits",
    "read_split", "iter_records",
    # folder layout
    "SHARDS_DIR", "PROGRESS_DIR", "CARD_NAME", "shard_paths", "marker_path",
    # HDF5 training cache
    "write_hdf5_cache",
    # manifest
    "MANIFEST_NAME", "write_manifest", "load_manifest", "dataset_preset", "dataset_checksum", "verify", "verify_dataset", "guard",
    "writer_versions",
    # statistics
    "dataset_statistics", "mis_kind", "MIS_KINDS",
    # file plumbing
    "write_text_atomic", "sha256_file", "temp_path", "commit",
    # fake records
    "make_fake_records",
]

"""The dataset manifest: ``manifest.json``, written last (the generation config, the sha256 of
every file, counts and statistics), read back with :func:`load_manifest`, and the integrity check
every reader runs against it (:func:`verify_dataset`, through :func:`guard`; :func:`verify` adds a
readability check), and the dataset's identity computed from the verified contents
(:func:`dataset_checksum`).
"""

from __future__ import annotations

import hashlib
import json
import re
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from fnlp_bench import __version__
from fnlp_bench.errors import UserError
from fnlp_bench.data.io import first_line, sha256_file, write_text_atomic
from fnlp_bench.data.layout import DATA_SUFFIXES, SHARDS_DIR
from fnlp_bench.data.schema import SCHEMA_VERSION, TABLES, check_hdf5, check_parquet, schema_message

MANIFEST_NAME = "manifest.json"


def writer_versions() -> dict[str, str]:
    """Versions of the libraries whose output bytes the determinism guarantee depends on."""
    import h5py  # lazy: h5py is slow to import and only its version is needed here

    return {
        "fnlp_bench": __version__,
        "pyarrow": pa.__version__,
        "h5py": h5py.__version__,
        "hdf5": h5py.version.hdf5_version,
        "numpy": np.__version__,
    }


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"manifest: {type(o).__name__} is not JSON serialisable")


def write_manifest(out_dir: Path | str, config: Mapping, files: Mapping[str, str], counts: Mapping,
                   statistics: Mapping, partial: Mapping | None = None) -> dict:
    """Write ``out_dir/manifest.json`` atomically (sorted keys, 2-space indent); return the manifest.

    The returned dict is what :func:`load_manifest` reads back (JSON types: lists, not tuples).

    ``files`` maps paths relative to ``out_dir`` (POSIX separators) to their sha256; the other
    arguments must be JSON-serialisable (numpy scalars are converted).  Also records
    ``schema_version`` and :func:`writer_versions`.  ``partial`` (split -> ``{"nlps", "of"}``) marks
    splits generated with ``--limit`` (a prefix of the preset); it is omitted when complete.
    """
    out = Path(out_dir)
    for f in files:
        p = Path(f)
        if p.is_absolute() or ".." in p.parts or f == MANIFEST_NAME:
            raise ValueError(f"manifest: file path {f!r} must be relative to the dataset directory")
    doc = {
        "schema_version": SCHEMA_VERSION,
        "config": config,
        "files": dict(files),
        "counts": counts,
        "statistics": statistics,
        "writer": writer_versions(),
    }
    if partial:
        doc["partial"] = dict(partial)
    text = json.dumps(doc, sort_keys=True, indent=2, allow_nan=False, default=_json_default) + "\n"
    write_text_atomic(out / MANIFEST_NAME, text)
    return json.loads(text)


def dataset_checksum(directory: Path | str) -> str:
    """The dataset's identity: sha256 of the map file name -> sha256 *of the files' contents*, as
    sorted compact JSON.

    The folder is verified first (:func:`verify_dataset`), so the map hashed is the one computed
    from the bytes on disk: a corrupted copy never reports the original's checksum.  The data files
    are byte-identical for the same preset and seed, but ``manifest.json`` itself also holds
    measured labelling times, so its own sha256 differs between two generations of the same data;
    this checksum does not: it names the data, whoever generated it.
    """
    files = verify_dataset(directory)
    return hashlib.sha256(json.dumps(files, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def load_manifest(directory: Path | str) -> dict:
    """Read ``manifest.json``; ``UserError`` if it is missing, unreadable, of another schema version,
    or lacks its ``files`` / ``counts`` / ``config`` maps."""
    path = Path(directory) / MANIFEST_NAME
    if not path.is_file():
        raise UserError(f"{path} not found; {directory} is not a finished fnlp-bench dataset "
                        f"(run fnlp-bench generate to create or finish it)")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise UserError(f"{path} is not valid JSON ({first_line(e)}); delete it and rerun fnlp-bench generate") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("files"), dict):
        raise UserError(f"{path} is not an fnlp-bench manifest (no 'files' map); rerun fnlp-bench generate")
    if doc.get("schema_version") != SCHEMA_VERSION:
        raise UserError(schema_message(str(path), doc.get("schema_version")))
    for key in ("counts", "config"):
        if not isinstance(doc.get(key), dict):
            raise UserError(f"{path} has no '{key}' map; it is not a complete fnlp-bench manifest: "
                            f"rerun fnlp-bench generate to rewrite it")
    return doc


def manifest_preset(manifest: Mapping) -> str | None:
    """The versioned preset name a loaded manifest records (None if it records none)."""
    preset = manifest.get("config", {}).get("preset")
    return preset.get("name") if isinstance(preset, Mapping) else preset


def dataset_preset(directory: Path | str) -> str | None:
    """The versioned preset name a dataset folder's manifest records (None if it records none)."""
    return manifest_preset(load_manifest(directory))


def check_manifest_version(d: Path) -> None:
    """``UserError`` if ``d`` has a manifest of another schema version (no manifest is fine)."""
    if (d / MANIFEST_NAME).is_file():
        load_manifest(d)


# ---------------------------------------------------------------------------------------------
# integrity: every reader of a folder with a manifest goes through guard() / verify_dataset()

#: (resolved path, size, mtime_ns, ctime_ns, inode) -> sha256 of the file's bytes, this process
_SHA_CACHE: dict[tuple, str] = {}
#: (resolved path, size, mtime_ns, ctime_ns, inode) -> {split: NLPs} of an nlps file, this process
_SPLIT_CACHE: dict[tuple, dict[str, int]] = {}
#: resolved folders being written by the generator (finalize reads them before the new manifest exists)
_WRITING: set[str] = set()
_SHARD_FILE = re.compile(r"(?:(?P<root>shards)/)?(?P<table>[a-z]+)/(?P<split>[A-Za-z0-9_+.]+)-(?P<k>[0-9]{5})\.parquet")
_H5_FILE = re.compile(r"(?P<split>[A-Za-z0-9_+.-]+)\.h5")


def _stat_key(path: Path) -> tuple:
    st = path.stat()
    return (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino)


def cached_sha256(path: Path) -> str:
    """sha256 of ``path``'s bytes, cached in this process by (path, size, mtime, ctime, inode): a file
    rewritten in any way (even with its mtime restored) is hashed again."""
    key = _stat_key(path)
    digest = _SHA_CACHE.get(key)
    if digest is None:
        digest = sha256_file(path)
        _SHA_CACHE[key] = digest
    return digest


@contextmanager
def writing(directory: Path | str) -> Iterator[None]:
    """While the generator finalises ``directory`` (new files, old manifest), its readers skip :func:`guard`."""
    key = str(Path(directory).resolve())
    _WRITING.add(key)
    try:
        yield
    finally:
        _WRITING.discard(key)


def guard(directory: Path | str) -> None:
    """What every reader calls first: a folder with a ``manifest.json`` must pass
    :func:`verify_dataset`; a folder without one (records written by hand, a bare shard root) is
    read as it is."""
    d = Path(directory)
    if str(d.resolve()) in _WRITING:
        return
    if (d / MANIFEST_NAME).exists() or (d / MANIFEST_NAME).is_symlink():
        verify_dataset(d)


def _data_files_on_disk(d: Path) -> list[str]:
    """Every file a reader could take for data: all files under the table folders (both shard
    roots, hidden ones included) and the ``*.parquet`` / ``*.h5`` files at the top."""
    out = []
    for p in sorted(d.iterdir()):
        if p.is_file() and p.name.endswith(DATA_SUFFIXES):
            out.append(p.name)
    shards = d / SHARDS_DIR
    if shards.is_dir():
        out += [p.relative_to(d).as_posix() for p in sorted(shards.rglob("*")) if p.is_file() or p.is_symlink()]
    for t in TABLES:
        if (d / t).is_dir():
            out += [p.relative_to(d).as_posix() for p in sorted((d / t).rglob("*")) if p.is_file() or p.is_symlink()]
    return out


def _split_counts(path: Path) -> dict[str, int]:
    key = _stat_key(path)
    got = _SPLIT_CACHE.get(key)
    if got is None:
        try:
            col = pq.read_table(path, columns=["split"])["split"].to_pylist()
        except Exception as e:  # noqa: BLE001 - sha256 matched, so this is a library problem, but say which file
            raise UserError(f"file {path} is not a readable Parquet file ({first_line(e)}); "
                            f"delete it and rerun fnlp-bench generate to rewrite it") from None
        got = {}
        for s in col:
            got[s] = got.get(s, 0) + 1
        _SPLIT_CACHE[key] = got
    return got


def verify_dataset(directory: Path | str) -> dict[str, str]:
    """Check a dataset folder against its manifest; return ``{file: sha256 of its bytes}``.

    Refused, each with a one-line :class:`UserError` naming the file and the fix: a manifest that is
    missing, unreadable, of another schema version, without ``files`` / ``counts`` / ``config`` or
    with no file; a listed file that is missing, not a file, or whose sha256 differs; a data file
    in the folder that the manifest does not list (a stray copy, or an entry removed from
    ``files``); a shard without its four tables, shards of a split not numbered 0..K-1, a split
    without its ``{split}.h5`` or one the manifest's ``counts`` does not name; a shard holding
    rows of another split; a split whose NLP count differs from ``counts``.  sha256s are cached in
    the process by (path, size, mtime, ctime, inode), so repeated reads cost a ``stat`` per file.
    """
    d = Path(directory)
    man_path = d / MANIFEST_NAME
    doc = load_manifest(d)
    listed: dict[str, str] = doc["files"]
    if not listed:
        raise UserError(f"{man_path} lists no files ('files' is empty); rerun fnlp-bench generate to rewrite it")
    fix = "rerun fnlp-bench generate into a fresh --out (or restore the file from the original dataset)"
    out: dict[str, str] = {}
    for name, digest in sorted(listed.items()):
        p = Path(name)
        if not isinstance(digest, str) or p.is_absolute() or ".." in p.parts:
            raise UserError(f"{man_path}: entry {name!r} is not a relative path with a sha256; {fix}")
        path = d / name
        if not path.is_file():
            raise UserError(f"file {path} listed in {man_path} is missing; {fix}")
        got = cached_sha256(path)
        if got != digest:
            raise UserError(f"file {path} is corrupted (sha256 mismatch); {fix}")
        out[name] = got
    for name in _data_files_on_disk(d):
        if name not in listed:
            raise UserError(f"file {d / name} is not listed in {man_path} (a stray file, or its entry was removed "
                            f"from 'files'); delete it if it is a stray copy, else {fix}")
    counts = doc["counts"]
    shards: dict[tuple[str, str, int], set[str]] = {}
    h5: set[str] = set()
    for name in listed:
        m = _SHARD_FILE.fullmatch(name)
        if m and m.group("table") in TABLES:
            shards.setdefault((m.group("root") or "", m.group("split"), int(m.group("k"))), set()).add(m.group("table"))
        elif (m := _H5_FILE.fullmatch(name)):
            h5.add(m.group("split"))
        else:
            raise UserError(f"{man_path}: entry {name!r} is not a shard table or {{split}}.h5 file; {fix}")
    per_split: dict[str, list[int]] = {}  # split -> shard numbers
    n_rows: dict[str, int] = {}  # split -> NLPs in its shards
    for (root, split, k), tables in sorted(shards.items()):
        shard = f"{root + '/' if root else ''}{{table}}/{split}-{k:05d}.parquet"
        lack = [t for t in TABLES if t not in tables]
        if lack:
            raise UserError(f"{man_path} lists shard {split}-{k:05d} without its {', '.join(lack)} table "
                            f"({d / shard.format(table=lack[0])}); {fix}")
        per_split.setdefault(split, []).append(k)
        nlps_file = d / shard.format(table="nlps")
        rows = _split_counts(nlps_file)
        if set(rows) - {split}:
            raise UserError(f"file {nlps_file} holds NLPs of split(s) {', '.join(sorted(set(rows) - {split}))}, "
                            f"not only {split!r}; {fix}")
        n_rows[split] = n_rows.get(split, 0) + rows.get(split, 0)
    splits = sorted(per_split)
    for split in sorted(set(splits) | set(counts) | h5):
        if split not in counts:
            raise UserError(f"{man_path} has files of split {split!r} but no count for it in 'counts'; {fix}")
        if split not in splits:
            raise UserError(f"{man_path} counts split {split!r} but lists no shard of it; {fix}")
        if split not in h5:
            raise UserError(f"{man_path} lists no {d / (split + '.h5')} for split {split!r}; {fix}")
        ks = sorted(per_split[split])
        if ks != list(range(len(ks))):
            missing = sorted(set(range(max(ks) + 1)) - set(ks))
            raise UserError(f"{man_path}: the shards of split {split!r} are not numbered 0..{len(ks) - 1} (shard "
                            f"{split}-{missing[0]:05d} is not listed); {fix}")
        n = n_rows[split]
        if not isinstance(counts[split], int) or n != counts[split]:
            raise UserError(f"{man_path} says split {split!r} has {counts[split]!r} NLPs, its shards hold {n}; "
                            f"the manifest was edited or a shard replaced: {fix}")
    return out


def verify(directory: Path | str) -> None:
    """Check the folder against its manifest (:func:`verify_dataset`), then that every listed file is
    readable and of this schema version.

    Raises :class:`UserError` with a one-line message naming the first offending file.
    """
    d = Path(directory)
    for name in sorted(verify_dataset(d)):
        path = d / name
        if name.endswith(".parquet"):
            check_parquet(path)
        elif name.endswith((".h5", ".hdf5")):
            check_hdf5(path)

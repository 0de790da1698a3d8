"""Which code a run came from: :func:`code_version` (the git commit of a checkout, else the package version)."""

from __future__ import annotations

import subprocess
from functools import lru_cache
from pathlib import Path

from fnlp_bench import __version__

__all__ = ["code_version"]


@lru_cache(maxsize=1)
def code_version() -> dict:
    """``{"package": fnlp_bench version, "git_commit": sha or None, "git_dirty": bool or None}``.

    The commit is read with ``git rev-parse HEAD`` in the package's folder when that folder is in a
    git checkout (and ``git`` runs); ``git_dirty`` says whether tracked files differ from it.
    An installed package (no checkout) records its version only.
    """
    here = Path(__file__).resolve().parent
    out = {"package": __version__, "git_commit": None, "git_dirty": None}
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10)
        if sha.returncode != 0:
            return out
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return out
    out["git_commit"] = sha.stdout.strip() or None
    out["git_dirty"] = bool(dirty.stdout.strip()) if dirty.returncode == 0 else None
    return out

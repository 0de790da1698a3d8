"""fnlp-bench: learning the feasibility of factored nonlinear programs in manipulation planning."""

from __future__ import annotations

import contextlib
import os
import sys

__version__ = "0.1.0"


def _import_pybullet_quietly() -> None:
    """PyBullet's C code prints its build time to stdout on import; keep stdout clean for JSON."""
    if "pybullet" in sys.modules:
        return
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        import pybullet  # noqa: F401
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        import pybullet  # noqa: F401

        with contextlib.suppress(Exception):
            import ctypes

            ctypes.CDLL(None).fflush(None)
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


_import_pybullet_quietly()

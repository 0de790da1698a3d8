"""fnlp-bench: learning the feasibility of factored nonlinear programs in manipulation planning."""

from __future__ import annotations

import contextlib
import os
import sys

__version__ = "0.1.0"


@contextlib.contextmanager
def quiet_c_stdout():
    """Silence C-level writes to stdout (file descriptor 1) inside the block.

    PyBullet's C code prints its build time on import and ``argv[0]=`` on connect; the CLI's
    stdout must stay clean JSON.  C buffers are flushed before stdout is restored.
    """
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        with contextlib.suppress(Exception):
            import ctypes

            ctypes.CDLL(None).fflush(None)
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


if "pybullet" not in sys.modules:
    with quiet_c_stdout():
        import pybullet  # noqa: F401

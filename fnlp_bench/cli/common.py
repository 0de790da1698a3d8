"""What every command of the ``fnlp-bench`` CLI shares: JSON output, file writes, options, errors.

Every command prints JSON on stdout (:func:`emit`; progress and warnings go to stderr).  User errors
(bad files, unknown names, invalid sequences) print one line ``error: ...`` on stderr and exit with
code 2, without a traceback (:func:`run`).  Default folders follow the newest ``quick`` preset
(:data:`DEFAULT_DATA`, :data:`DEFAULT_LEADERBOARD`: where ``fnlp-bench reproduce --preset quick``
writes).

The command modules import the pipeline inside their command functions (lazy by design): torch,
PyBullet, the solver and matplotlib are slow to import, and each command pays only for what it
uses.  What this module imports at the top (the dataset package, hence the scene and action
code) is what the options' defaults and the shared helpers need.
"""

from __future__ import annotations

import json
import os
import sys
import traceback
from pathlib import Path
from typing import Optional

import click
import numpy as np
import typer
from typer.core import TyperGroup

from fnlp_bench.core import Scene, instance as random_instance, load_actions
from fnlp_bench.data import get_preset, load_manifest, write_text_atomic
from fnlp_bench.data.io import first_line
from fnlp_bench.errors import UserError

try:  # typer >= 0.20 vendors its own copy of click, and its commands raise that copy's exceptions
    from typer._click.exceptions import ClickException as _VendoredClickException  # type: ignore[import-not-found]
except ImportError:
    _VendoredClickException = None
#: click's exception base classes (usage errors): click's own, and typer's vendored copy if any
CLICK_EXCEPTIONS: tuple[type, ...] = (click.ClickException,) + (
    (_VendoredClickException,) if _VendoredClickException is not None else ())
#: click's control-flow exceptions (Exit, Abort) of both copies: they pass through the error handler
_CLICK_CONTROL: tuple[type, ...] = (click.exceptions.Exit, click.exceptions.Abort, typer.Exit, typer.Abort)

#: the versioned name the ``quick`` alias stands for (``reproduce --preset quick`` writes ``data/<it>``)
QUICK: str = get_preset("quick").name
#: default dataset folder of the commands that read one
DEFAULT_DATA: Path = Path("data") / QUICK
#: default leaderboard folder of ``report`` and ``table3``
DEFAULT_LEADERBOARD: Path = Path("leaderboard") / QUICK


def jsonable(o):
    """``o`` with numpy values as Python ones, sets as sorted lists, tuples as lists, NaN / inf as None."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in (sorted(o) if isinstance(o, (set, frozenset)) else o)]
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o


def emit(obj: dict) -> None:
    """Print a command's result as JSON on stdout."""
    typer.echo(json.dumps(jsonable(obj), indent=2))


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` (newline-terminated) to ``path``, parents created, via a temporary file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, text if text.endswith("\n") else text + "\n")


def _unreadable(path: Path, what: str, e: BaseException) -> UserError:
    """The one-line error of a file that opened but cannot be parsed as ``what`` (not caught by its parser)."""
    if isinstance(e, UnicodeDecodeError):
        return UserError(f"{what} {str(path)!r} is not UTF-8 text ({e.reason} at byte {e.start}); save it as UTF-8")
    if isinstance(e, RecursionError):
        return UserError(f"{what} {str(path)!r} is nested too deeply to read; give a {what} of the documented format")
    return UserError(f"{what} {str(path)!r} holds a number too large for a float ({first_line(e)}); "
                     "use coordinates and sizes in metres")


def read_scene(path: Path) -> Scene:
    """:meth:`Scene.load` with every input problem (encoding, nesting, huge numbers) a one-line UserError."""
    try:
        return Scene.load(str(path))
    except (UnicodeDecodeError, RecursionError, OverflowError) as e:
        raise _unreadable(path, "scene file", e) from None


def read_actions(path: Path, scene: Scene) -> list:
    """:func:`load_actions` (with a UserError for non-UTF-8 text), refusing an empty file."""
    try:
        acts = load_actions(str(path), scene)
    except (UnicodeDecodeError, RecursionError, OverflowError) as e:
        raise _unreadable(path, "action file", e) from None
    if not acts:
        raise UserError(f"{path}: no actions found; write one action per line, e.g. 'pick r0 b0'")
    return acts


def instance(scene: Optional[Path], actions: Optional[Path], robots: int, blocks: int, obstacles: int,
             actions_len: int, seed: int):
    """(scene, actions) from files, or a seeded random Train-like instance."""
    if (scene is None) != (actions is None):
        raise UserError("give both --scene and --actions, or neither (then a random instance is drawn from --seed)")
    if scene is not None:
        sc = read_scene(scene)
        return sc, read_actions(actions, sc)
    return random_instance(np.random.default_rng(seed), robots=robots, blocks=blocks, obstacles=obstacles,
                           length=actions_len)


def _blocking_ancestor(path: Path, option: str) -> None:
    """A UserError when a part of ``path``'s folder is a file, or the nearest existing folder is read-only."""
    anc = path.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if anc.exists() and not anc.is_dir():
        raise UserError(f"{option} {path}: {anc} is a file, not a folder; choose another path")
    if anc.exists() and not os.access(anc, os.W_OK | os.X_OK):
        raise UserError(f"{option} {path}: folder {anc} is not writable; choose a path you may write")


def check_out_file(path: Optional[Path], option: str = "--out") -> None:
    """A one-line UserError, before any work, when output file ``path`` cannot be written."""
    if path is None:
        return
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{option} {path}: is a folder; give a file name (e.g. {path / 'out.json'})")
    if path.exists() and not os.access(path, os.W_OK):
        raise UserError(f"{option} {path}: file is not writable; choose another path")
    _blocking_ancestor(path, option)


def check_out_dir(path: Optional[Path], option: str = "--out") -> None:
    """A one-line UserError, before any work, when output folder ``path`` cannot be made or written."""
    if path is None:
        return
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} {path}: is a file, not a folder; give a folder path")
    if path.is_dir() and not os.access(path, os.W_OK | os.X_OK):
        raise UserError(f"{option} {path}: folder is not writable; choose a path you may write")
    _blocking_ancestor(path, option)


def check_data(data: Path) -> None:
    """A one-line UserError when ``data`` is not a dataset folder (missing, wrong schema version)."""
    load_manifest(data)


SCENE_OPT = typer.Option(None, "--scene", help="Scene JSON file (see docs/formulation.md).")
ACTIONS_OPT = typer.Option(None, "--actions", help="Action file, one action per line ('pick r0 b0').")
ROBOTS_OPT = typer.Option(2, "--robots", min=1, max=3, help="Robots in a random scene.")
BLOCKS_OPT = typer.Option(3, "--blocks", min=1, help="Blocks in a random scene (its actions move them).")
OBST_OPT = typer.Option(2, "--obstacles", min=0, help="Obstacles in a random scene.")
LEN_OPT = typer.Option(5, "--actions-len", min=2, help="Length of a random action sequence.")
SEED_OPT = typer.Option(0, "--seed", min=0, help="Seed of the random instance.")
DATA_OPT = typer.Option(DEFAULT_DATA, "--data", help="Dataset folder (fnlp-bench generate).")
WORKERS_OPT = typer.Option(max(1, (os.cpu_count() or 1)), min=1, help="Worker processes.")


#: exit code of an expected error (bad input, unreadable or unwritable path, unreachable service)
EXIT_USER = 2
#: exit code of an unexpected exception (a bug: "internal error ... please report")
EXIT_INTERNAL = 1
#: set by the global ``--debug`` option (or FNLP_BENCH_DEBUG=1): errors also print their traceback
DEBUG = {"on": False}


def _path_of(e: OSError) -> str:
    """The path an OSError is about: the target of a rename (``filename2``), else ``filename``."""
    name = e.filename2 if getattr(e, "filename2", None) is not None else e.filename
    return str(name) if name is not None else ""


def describe_error(e: BaseException) -> Optional[str]:
    """The one-line ``error:`` message of an expected error class, or None for an unexpected one (a bug).

    Expected: :class:`UserError`; I/O errors (missing, folder-for-file, file-for-folder, permission,
    timeouts: OSError); text that is not UTF-8; invalid or too deeply nested JSON; Optuna storage URLs
    (SQLAlchemy errors) and Dask connections (``distributed`` errors) that reach the top unmapped.
    """
    if isinstance(e, UserError):
        return str(e)
    if isinstance(e, UnicodeDecodeError):
        return f"input is not UTF-8 text ({e.reason} at byte {e.start}); save the file as UTF-8"
    if isinstance(e, json.JSONDecodeError):
        return f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}; fix the file"
    if isinstance(e, RecursionError):
        return "input nested too deeply to read (RecursionError); give a flat file of the documented format"
    if isinstance(e, OSError):
        path = _path_of(e)
        at = f"{path}: " if path else ""
        if isinstance(e, FileNotFoundError):
            return f"{at}no such file or folder; check the path"
        if isinstance(e, IsADirectoryError):
            return f"{at}is a folder where a file is needed; give a file path"
        if isinstance(e, (NotADirectoryError, FileExistsError)):
            return f"{at}a file is in the way where a folder is needed; remove it or choose another path"
        if isinstance(e, PermissionError):
            return f"{at}permission denied; choose a path you may read and write"
        if isinstance(e, TimeoutError):
            return f"{at}timed out ({first_line(e)}); check the address and that the service runs"
        return f"{at}{e.strerror or first_line(e)}"
    module = type(e).__module__ or ""
    if module.split(".")[0] in ("sqlalchemy", "optuna"):
        return f"storage error ({type(e).__name__}: {first_line(e)}); check the --storage URL, " \
               "e.g. sqlite:///runs/tune/optuna.db"
    if module.split(".")[0] == "distributed":
        return f"Dask error ({type(e).__name__}: {first_line(e)}); check the --scheduler address " \
               "(tcp://HOST:8786) or use --scheduler local"
    return None


def report_error(e: BaseException) -> int:
    """Print ``error: ...`` (expected) or ``internal error: ...`` (a bug) as one line on stderr; the exit code.

    With ``--debug`` the traceback comes first.
    """
    if DEBUG["on"]:
        traceback.print_exception(e, file=sys.stderr)
    msg = describe_error(e)
    if msg is not None:
        typer.echo(f"error: {' '.join(msg.split())}", err=True)
        return EXIT_USER
    typer.echo(f"internal error: {type(e).__name__}: {' '.join(first_line(e).split())} "
               "(please report; rerun with --debug for the traceback)", err=True)
    return EXIT_INTERNAL


class Group(TyperGroup):
    """The top-level command group: every command's exceptions go through :func:`report_error`.

    Usage errors (click's) and exits pass through (typer prints them with the usage text, exit 2);
    any other exception becomes one line on stderr and :data:`EXIT_USER` or :data:`EXIT_INTERNAL`.
    Being the group itself, this holds for the console script, ``python -m`` and typer's CliRunner.
    """

    def invoke(self, ctx):  # noqa: D102 (click's)
        try:
            return super().invoke(ctx)
        except CLICK_EXCEPTIONS + _CLICK_CONTROL:
            raise
        except KeyboardInterrupt:
            typer.echo("interrupted", err=True)
            raise SystemExit(130) from None
        except Exception as e:  # noqa: BLE001 (this is the one top-level handler)
            raise SystemExit(report_error(e)) from None


def set_debug(debug: bool) -> None:
    """The global ``--debug`` option's callback."""
    DEBUG["on"] = bool(debug)


DEBUG_OPT = typer.Option(False, "--debug", envvar="FNLP_BENCH_DEBUG",
                         help="On an error, also print the traceback (to report a bug).")


def run(app: typer.Typer) -> None:
    """Run ``app`` as the console entry point (errors: :class:`Group`; exit 2 user error, 1 internal)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        rv = app(standalone_mode=False)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except typer.Abort:
        typer.echo("aborted", err=True)
        sys.exit(1)
    except Exception as e:  # usage errors (unknown option, extra argument, bad value)
        if isinstance(e, CLICK_EXCEPTIONS):
            e.show()
            sys.exit(2)
        sys.exit(report_error(e))  # raised outside a command (e.g. while building the app)
    sys.exit(rv if isinstance(rv, int) else 0)

"""The ``fnlp-bench`` command line (``python -m fnlp_bench`` and ``python -m fnlp_bench.cli`` work too).

One module per command group: :mod:`~fnlp_bench.cli.nlp` (solve, scene, render, extract, demo),
:mod:`~fnlp_bench.cli.data` (generate, info, validate), :mod:`~fnlp_bench.cli.learn` (train,
evaluate, tune), :mod:`~fnlp_bench.cli.bench` (bench ..., report, table3, reproduce) and
:mod:`~fnlp_bench.cli.plan` (plan, tamp); what they
share (JSON output, options, the one top-level error handler :class:`~fnlp_bench.cli.common.Group`) is in :mod:`~fnlp_bench.cli.common`.  The commands
hold no pipeline code: each calls the package that does the work.  :data:`app` is the Typer app,
:func:`main` the console entry point (``fnlp_bench.cli:main``).
"""

from __future__ import annotations

import typer

from fnlp_bench.cli import bench, data, learn, nlp, plan
from fnlp_bench.cli.common import DEBUG_OPT, EXIT_INTERNAL, EXIT_USER, Group, run, set_debug

__all__ = ["app", "main"]

app = typer.Typer(add_completion=False, no_args_is_help=True, cls=Group,
                  help="Datasets and benchmarks for learning the feasibility of Factored-NLPs in manipulation planning.  "
                       f"Exit codes: 0 ok, {EXIT_USER} bad input (one line 'error: ...' on stderr, or a usage error), "
                       f"{EXIT_INTERNAL} internal error (a bug: rerun with --debug for the traceback); solve: 3 when its "
                       "witness fails the PyBullet check.")


@app.callback()
def _global_options(debug: bool = DEBUG_OPT) -> None:
    """Options of every command (give them before the command: fnlp-bench --debug solve ...)."""
    set_debug(debug)


app.add_typer(bench.bench_app, name="bench")
for _command in nlp.COMMANDS + data.COMMANDS + learn.COMMANDS + bench.COMMANDS + plan.COMMANDS:
    app.command()(_command)
del _command


def main() -> None:
    """Console entry point: user errors -> one line ``error: ...`` on stderr, exit code 2; bugs -> exit 1."""
    run(app)

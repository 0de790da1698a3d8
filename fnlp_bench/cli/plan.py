"""CLI commands of the planner: ``plan`` (one goal in one scene) and ``tamp`` (the §V-E table)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from fnlp_bench.cli.common import SEED_OPT, atomic_write, check_out_file, emit, read_scene

RUN_OPT = typer.Option(None, "--run", help="A training run directory of a GNN (for gnn+e / gnn+g1).")


def plan(scene: Path = typer.Option(..., "--scene", help="Scene JSON (fnlp-bench scene --out ...)."),
         goal: str = typer.Option(..., "--goal", help="Goal, e.g. 'on b0 pad1, on b1 b0' or 'tower b2 b0 on pad0'."),
         method: str = typer.Option("gnn+e", "--method", help="gnn+e | gnn+g1 | expert | general1 | general2."),
         run: Optional[Path] = RUN_OPT,
         max_length: int = typer.Option(10, "--max-length", min=0, help="Longest candidate plan (actions)."),
         time_budget: Optional[float] = typer.Option(None, "--time-budget", help="Stop after this many seconds."),
         restarts: int = typer.Option(3, min=1, help="SLSQP restarts per verdict."),
         extraction_restarts: Optional[int] = typer.Option(None, "--extraction-restarts", min=1,
                                                           help="Restarts of conflict extraction's questions "
                                                           "(default: --restarts)."),
         seed: int = SEED_OPT,
         as_json: bool = typer.Option(False, "--json", help="Print the full JSON result."),
         witness_out: Optional[Path] = typer.Option(None, help="Write the plan's witness (JSON) here."),
         actions_out: Optional[Path] = typer.Option(None, help="Write the plan as an action file (one action "
                                                    "per line) for 'render --actions' / 'solve'."),
         grasp_modes: str = typer.Option("top", "--grasp-modes", help="Comma-separated grasp modes each pick and "
                                         "handover is tried with, in order (top, flip, side, side-flip)."),
         progress: bool = typer.Option(True, help="A live progress line on stderr.")) -> None:
    """Plan for a goal: candidates shortest first, conflicts learned with METHOD prune the rest."""
    from fnlp_bench.core.goals import parse_goal
    from fnlp_bench.plan import plan as run_plan  # lazy: scipy, torch for the GNN methods

    check_out_file(witness_out, "--witness-out")
    check_out_file(actions_out, "--actions-out")
    sc = read_scene(scene)
    g = parse_goal(goal, sc)
    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm  # lazy: only for the progress line

        bar = tqdm(total=0, file=sys.stderr, bar_format="{desc}", leave=False)

    def show(r) -> None:
        if bar is not None:
            bar.set_description_str(f"plan: {r.candidates_generated} candidates, {r.candidates_pruned} pruned, "
                                    f"{r.candidates_solved} solved, {len(r.conflicts)} conflicts, "
                                    f"{r.extraction_nlps} extraction NLPs, {r.total_time_s:.1f} s")

    res = run_plan(sc, g, method, run, max_length=max_length, time_budget_s=time_budget, seed=seed,
                   restarts=restarts, progress=show, grasp_modes=grasp_modes.split(","),
                   extraction_restarts=extraction_restarts)
    if bar is not None:
        bar.close()
    if witness_out is not None and res.witness is not None:
        atomic_write(witness_out, json.dumps({k: v.tolist() for k, v in res.witness.items()}, indent=1))
    if actions_out is not None and res.plan is not None:
        atomic_write(actions_out, "".join(f"{a}\n" for a in res.plan))
    out = res.summary()
    if not as_json:
        out.pop("conflicts")
        out["conflicts_learned"] = len(res.conflicts)
    emit(out)


def tamp(run: Optional[Path] = RUN_OPT,
         problems: str = typer.Option("tamp-v2", "--problems", help="A planning problem set (datasets/problems/NAME)."),
         methods: str = typer.Option("gnn+e,gnn+g1,expert,general2", help="Comma-separated planner methods."),
         version: Optional[str] = typer.Option(None, help="Leaderboard folder (default: the run's dataset preset)."),
         out_root: Path = typer.Option(Path("leaderboard"), "--out-root", help="Leaderboard root folder."),
         limit: Optional[int] = typer.Option(None, help="Only the first N goals per setting."),
         time_budget: Optional[float] = typer.Option(None, "--time-budget", help="Seconds per goal and method "
                                                     "(default: TAMP_BUDGET_S, 600)."),
         verify: int = typer.Option(50, help="Pruned candidates solved for the soundness count."),
         workers: int = typer.Option(1, help="Processes planning (goal, method) pairs, one core each."),
         grasp_modes: str = typer.Option("top", "--grasp-modes", help="Comma-separated grasp modes each pick and "
                                         "handover is tried with, in order."),
         extraction_restarts: Optional[int] = typer.Option(None, "--extraction-restarts", min=1,
                                                           help="Restarts of conflict extraction's questions "
                                                           "(default: the candidate solve's, 3)."),
         verify_restarts: Optional[int] = typer.Option(None, "--verify-restarts", min=0,
                                                       help="Fresh starts each conflict must resist before it is "
                                                       "stored (default 3; 0: the neighbour-witness check only)."),
         extraction_staged: Optional[bool] = typer.Option(None, "--extraction-staged/--no-extraction-staged",
                                                          help="The staged start in conflict extraction's solves "
                                                          "(default on).")) -> None:
    """The planner table (paper §V-E): leaderboard/VERSION/tamp.{md,csv,json}."""
    from fnlp_bench.bench.tamp import TAMP_BUDGET_S, run_tamp, write_tamp  # lazy: scipy, torch

    ms = [m.strip() for m in methods.split(",") if m.strip()]
    budget = TAMP_BUDGET_S if time_budget is None else time_budget
    result = run_tamp(run, problems, ms, limit=limit, time_budget_s=budget, verify=verify, workers=workers,
                      grasp_modes=grasp_modes.split(","), progress=lambda s: typer.echo(s, err=True),
                      options={k: v for k, v in (("extraction_restarts", extraction_restarts),
                                                 ("verify_restarts", verify_restarts),
                                                 ("extraction_staged", extraction_staged)) if v is not None})
    paths = write_tamp(result, out_root, version)
    emit({"written": [str(p) for p in paths], "rows": result["rows"]})


COMMANDS = (plan, tamp)

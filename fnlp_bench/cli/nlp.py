"""CLI commands on one NLP: ``solve``, ``scene``, ``render``, ``extract``, and the end-to-end ``demo``."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Optional

import typer

from fnlp_bench.cli.common import (
    ACTIONS_OPT, BLOCKS_OPT, LEN_OPT, OBST_OPT, ROBOTS_OPT, SCENE_OPT, SEED_OPT, atomic_write, check_out_file, emit,
    instance, read_scene,
)
from fnlp_bench.core import format_actions
from fnlp_bench.data import commit, temp_path
from fnlp_bench.data.io import cleanup
from fnlp_bench.errors import UserError, suggest
from fnlp_bench.nlp import build_nlp

#: ``extract --method`` choices
EXTRACT_METHODS = ("deletion", "quickxplain", "expert", "oracle", "enumerate")
#: exit code of ``solve`` when its feasible witness fails the PyBullet check (docs/scene.md "Exit codes")
WITNESS_CHECK_EXIT = 3


def solve(scene: Optional[Path] = SCENE_OPT, actions: Optional[Path] = ACTIONS_OPT, robots: int = ROBOTS_OPT,
          blocks: int = BLOCKS_OPT, obstacles: int = OBST_OPT, actions_len: int = LEN_OPT, seed: int = SEED_OPT,
          restarts: int = typer.Option(3, min=1, help="SLSQP restarts before declaring infeasible."),
          check: bool = typer.Option(True, help="Check a feasible witness in PyBullet."),
          witness_out: Optional[Path] = typer.Option(None, help="Write the witness (JSON) here.")) -> None:
    """Solve the Factored-NLP of a scene and an action sequence; print a JSON summary.

    Exit code 3 when the solver's feasible witness fails the PyBullet check (the summary is still printed).
    """
    from fnlp_bench.solve import check_witness, solve as solve_nlp  # lazy: scipy and PyBullet (start-up time)

    check_out_file(witness_out, "--witness-out")
    sc, acts = instance(scene, actions, robots, blocks, obstacles, actions_len, seed)
    t0 = time.perf_counter()
    nlp = build_nlp(sc, acts)
    build_s = time.perf_counter() - t0
    res = solve_nlp(nlp, restarts=restarts)
    out = {"actions": [str(a) for a in acts], **res.summary(), "build_time_s": build_s}
    out["n_variables"] = len(nlp.variables)
    out["n_constraints"] = len(nlp.constraints)
    if res.feasible and check:
        out["pybullet_check"] = check_witness(nlp, res.witness).summary()
    else:
        out["pybullet_check"] = None
    if witness_out is not None and res.witness is not None:
        atomic_write(witness_out, json.dumps({k: v.tolist() for k, v in res.witness.items()}, indent=1))
    emit(out)
    if out["pybullet_check"] is not None and not out["pybullet_check"]["ok"]:
        failed = (out["pybullet_check"]["failures"] or ["?"])[0]
        typer.echo(f"error: the solver's witness fails the PyBullet check ({failed}); the feasible verdict is not "
                   f"confirmed (exit code {WITNESS_CHECK_EXIT}, docs/scene.md 'Exit codes')", err=True)
        raise typer.Exit(WITNESS_CHECK_EXIT)


def scene(out: Path = typer.Option(..., "--out", help="Where to write the scene JSON."), robots: int = ROBOTS_OPT,
          blocks: int = BLOCKS_OPT, obstacles: int = OBST_OPT, seed: int = SEED_OPT,
          actions_out: Optional[Path] = typer.Option(None, help="Also write a random action sequence here."),
          actions_len: int = LEN_OPT) -> None:
    """Write a seeded random scene (and optionally a random valid action sequence)."""
    check_out_file(out, "--out")
    check_out_file(actions_out, "--actions-out")
    sc, acts = instance(None, None, robots, blocks, obstacles, actions_len, seed)
    atomic_write(out, sc.to_json())
    if actions_out is not None:
        atomic_write(actions_out, format_actions(acts))
    emit({"scene": str(out), "actions": str(actions_out) if actions_out else None,
          "robots": len(sc.robots), "objects": len(sc.objects)})


def render(out: Path = typer.Option(..., "--out", help="Image file to write (.png, .pdf or .svg)."),
           scene: Optional[Path] = SCENE_OPT, actions: Optional[Path] = ACTIONS_OPT, robots: int = ROBOTS_OPT,
           blocks: int = BLOCKS_OPT, obstacles: int = OBST_OPT, actions_len: int = LEN_OPT, seed: int = SEED_OPT,
           keyframe: Optional[int] = typer.Option(None, help="Solve the NLP and render this keyframe of the witness "
                                                  "(needs an action sequence: --actions with --scene)."),
           width: int = typer.Option(640, min=16), height: int = typer.Option(480, min=16),
           labels: bool = typer.Option(True, help="Draw the robots' and objects' names at their positions."),
           fmt: Optional[str] = typer.Option(None, "--format", help="png | pdf | svg (default: --out's suffix); "
                                             "pdf / svg embed the render as an image, labels as vector text.")
           ) -> None:
    """Render a scene (robots at home, objects at their start) or a solved keyframe with PyBullet's TinyRenderer.

    ``--scene S`` alone renders S at the start; ``--scene S --actions A`` (or a random instance from
    ``--seed``) also allows ``--keyframe``.
    """
    from fnlp_bench.core.world import IMAGE_FORMATS, BulletWorld, image_format  # lazy: PyBullet
    from fnlp_bench.solve import solve as solve_nlp  # lazy: scipy and PyBullet (start-up time)
    from fnlp_bench.solve import apply_witness  # lazy: PyBullet

    suffix = out.suffix.lower().lstrip(".")
    if suffix not in IMAGE_FORMATS:
        raise UserError(f"--out {out}: expected a .png, .pdf or .svg file name")
    if fmt is not None and image_format(out, fmt) != suffix:
        raise UserError(f"--out {out} does not match --format {fmt}; name the file .{fmt.lower()}")
    check_out_file(out, "--out")
    if scene is not None and actions is None:
        if keyframe is not None:
            raise UserError(f"--keyframe {keyframe} needs the action sequence: add --actions FILE "
                            "(or leave out --keyframe to render the start)")
        sc, acts = read_scene(scene), []
    else:
        sc, acts = instance(scene, actions, robots, blocks, obstacles, actions_len, seed)
    info: dict = {"out": str(out)}
    with BulletWorld(sc) as world:
        if keyframe is not None:
            if not 0 <= keyframe <= len(acts):
                raise UserError(f"--keyframe {keyframe}: the sequence has keyframes 0..{len(acts)}")
            nlp = build_nlp(sc, acts)
            res = solve_nlp(nlp)
            if not res.feasible:
                raise UserError("the NLP is infeasible (no witness to render); render without --keyframe, "
                                "or pick a feasible instance with 'fnlp-bench solve'")
            apply_witness(world, nlp, res.witness, keyframe)
            info["keyframe"] = keyframe
            info["action"] = str(acts[keyframe - 1]) if keyframe else "start"
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = temp_path(out)
        try:
            world.render(str(tmp), width=width, height=height, labels=labels, fmt=suffix)
            commit([(tmp, out)])
        finally:
            cleanup([tmp])  # no partial image left by a failed render
    emit(info)


def extract(scene: Optional[Path] = SCENE_OPT, actions: Optional[Path] = ACTIONS_OPT, robots: int = ROBOTS_OPT,
            blocks: int = BLOCKS_OPT, obstacles: int = OBST_OPT, actions_len: int = LEN_OPT,
            seed: int = SEED_OPT,
            method: str = typer.Option("quickxplain", help=" | ".join(EXTRACT_METHODS)),
            max_mis: int = typer.Option(10, min=1, help="Most conflicts to enumerate (method enumerate).")) -> None:
    """Find minimal infeasible subgraphs (conflicts) of an NLP; print them as variable names."""
    from fnlp_bench.conflicts import extract as extract_conflicts  # lazy: scipy and PyBullet (start-up time)

    if method not in EXTRACT_METHODS:
        raise UserError(f"unknown method {method!r}{suggest(method, EXTRACT_METHODS)}")
    sc, acts = instance(scene, actions, robots, blocks, obstacles, actions_len, seed)
    nlp = build_nlp(sc, acts)
    out = {"actions": [str(a) for a in acts], **extract_conflicts(nlp, method, max_mis=max_mis)}
    emit(out)


def demo(out: Path = typer.Option(Path("out/demo"), "--out", help="Output folder."),
         n: int = typer.Option(8, min=1, help="Random Train-size instances to solve."),
         seed: int = typer.Option(0, min=0)) -> None:
    """End-to-end quick run: random scenes → sequences → NLPs → solve → PyBullet check → conflicts → render."""
    from fnlp_bench.bench import demo as run  # lazy: the benchmark package imports torch

    emit(run(out, n=n, seed=seed))


#: this module's commands, in help order
COMMANDS = (solve, scene, render, extract, demo)

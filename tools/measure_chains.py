"""Measure solve time and peak memory against sequence length for pick/place and handover chains
(the numbers behind ``docs/scene.md``, "Workspace", and ``core.limits.MAX_ACTIONS``).

Scene: one table, two robots 0.7 m apart, three blocks between them.  ``pp`` chains pick and place
the blocks in turn with r0; ``hand`` chains hand b1 back and forth (pick, handover, place on the
table).  Each length runs in a fresh process (peak RSS is per process); prints one JSON line per
length.  Lengths above ``MAX_ACTIONS`` are built from ``Action`` objects, past the parser's bound.

    python tools/measure_chains.py --kind pp hand --lengths 10 30 50
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

SCENE = {"tables": [{"name": "table", "x": 0.0, "y": 0.0, "yaw": 0.0, "size": [2.3, 1.24, 0.1], "top_z": 0.6}],
         "robots": [{"name": "r0", "x": -0.35, "y": -0.3, "z": 0.6, "yaw": 1.5708},
                    {"name": "r1", "x": 0.35, "y": -0.3, "z": 0.6, "yaw": 1.5708}],
         "objects": [{"name": f"b{i}", "kind": "block", "size": [0.06, 0.15, 0.09], "parent": "table",
                      "start": [x, y, 0.0]} for i, (x, y) in enumerate([(-0.15, 0.1), (0.0, 0.25), (0.15, 0.1)])]}


def chain(kind: str, length: int) -> list[tuple[str, str, str | None]]:
    """``(verb, robot, object, target)`` of the first ``length`` actions of a ``pp`` or ``hand`` chain."""
    out: list = []
    i = 0
    while len(out) < length:
        if kind == "hand":
            a, c = ("r0", "r1") if i % 2 == 0 else ("r1", "r0")
            out += [("pick", a, "b1", None), ("handover", a, "b1", c), ("place", c, "b1", "table")]
        else:
            b = f"b{i % 3}"
            out += [("pick", "r0", b, None), ("place", "r0", b, "table")]
        i += 1
    return out[:length]


def run_one(kind: str, length: int) -> dict:
    from fnlp_bench.core import Action, Scene
    from fnlp_bench.nlp import build_nlp
    from fnlp_bench.solve import solve

    sc = Scene.from_dict(SCENE)
    acts = [Action(v, r, o, t) for v, r, o, t in chain(kind, length)]
    t0 = time.perf_counter()
    nlp = build_nlp(sc, acts)
    t1 = time.perf_counter()
    res = solve(nlp)
    t2 = time.perf_counter()
    return {"kind": kind, "length": length, "build_s": round(t1 - t0, 3), "solve_s": round(t2 - t1, 3),
            "feasible": res.feasible, "status": res.status, "n_free_scalars": res.n_free_scalars,
            "n_rows": res.n_rows, "iterations": res.iterations,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kind", nargs="+", default=["pp", "hand"], choices=["pp", "hand"])
    ap.add_argument("--lengths", nargs="+", type=int, default=[10, 30, 50])
    ap.add_argument("--timeout", type=float, default=900.0, help="Seconds per length.")
    ap.add_argument("--one", nargs=2, metavar=("KIND", "LENGTH"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        print(json.dumps(run_one(a.one[0], int(a.one[1]))))
        return
    for kind in a.kind:
        for n in a.lengths:
            try:
                r = subprocess.run([sys.executable, __file__, "--one", kind, str(n)], capture_output=True, text=True,
                                   timeout=a.timeout)
                line = r.stdout.strip().splitlines()[-1] if r.returncode == 0 else json.dumps(
                    {"kind": kind, "length": n, "error": r.stderr.strip().splitlines()[-1:]})
            except subprocess.TimeoutExpired:
                line = json.dumps({"kind": kind, "length": n, "timeout_s": a.timeout})
            print(line, flush=True)


if __name__ == "__main__":
    main()

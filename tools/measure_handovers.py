"""Measure how often handovers are infeasible under a grasp-mode mix (issue #18 targets).

Draws Train-distribution NLPs (2 robots, 3 blocks, 2 obstacles, 4-7 actions, through
``core.sampling.instance`` with ``grasp_modes``), solves each whole NLP and prints JSON: the
infeasible share of the NLPs with a handover, the overall infeasible share and, on a subsample
(``--label``), the share of MIS that contain a handover ``Kin`` (handover conflicts), labelled by
``fnlp_bench.conflicts.label_nlp``.

    python tools/measure_handovers.py --n 150 --mix '{"pick": {"top": 1, "flip": 1}, "handover": {"side": 1, "side-flip": 1}}'
    python tools/measure_handovers.py --n 150 --mix none      # today's draw (all top grasps)
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fnlp_bench.core.sampling import instance  # noqa: E402
from fnlp_bench.nlp import build_nlp  # noqa: E402
from fnlp_bench.solve import solve  # noqa: E402


def measure(n: int, mix: dict | None, seed0: int = 0, label: int = 0, progress=None) -> dict:
    """The JSON summary of ``n`` instances (seeds ``seed0 ..``); ``progress(i, has_handover,
    feasible)`` is called after each solve."""
    t0 = time.perf_counter()
    rows = []
    for i in range(n):
        scene, acts = instance(np.random.default_rng(seed0 + i), grasp_modes=mix)
        nlp = build_nlp(scene, acts)
        r = solve(nlp)
        rows.append((any(a.kind == "handover" for a in acts), bool(r.feasible), nlp))
        if progress is not None:
            progress(seed0 + i, rows[-1][0], rows[-1][1])
    ho = [f for h, f, _ in rows if h]
    out = {"mix": mix, "n": n, "n_with_handover": len(ho),
           "infeasible_share": round(1 - float(np.mean([f for _, f, _ in rows])), 3),
           "infeasible_share_with_handover": round(1 - float(np.mean(ho)), 3) if ho else None,
           "infeasible_share_without_handover": round(1 - float(np.mean([f for h, f, _ in rows if not h])), 3)}
    if label:
        from fnlp_bench.conflicts import label_nlp  # lazy: only with --label (slow)
        n_mis = n_ho = 0
        for h, f, nlp in [r for r in rows if not r[1]][:label]:
            lab = label_nlp(nlp)
            for mis in lab.mis:
                n_mis += 1
                cons = nlp.induced_constraints(list(mis))
                n_ho += any(c.type == "Kin" and c.subtype == "handover" for c in cons)
        out["labelled_infeasible_nlps"] = min(label, sum(1 for r in rows if not r[1]))
        out["n_mis"] = n_mis
        out["handover_mis_share"] = round(n_ho / n_mis, 3) if n_mis else None
    out["seconds"] = round(time.perf_counter() - t0, 1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=150)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--mix", default="none", help="JSON grasp-mode mix for core.sampling.instance, or 'none'")
    ap.add_argument("--label", type=int, default=0, help="label this many infeasible NLPs (MIS kinds)")
    ap.add_argument("--progress", action="store_true", help="also print one JSON line per instance")
    a = ap.parse_args()
    mix = None if a.mix == "none" else json.loads(a.mix)

    def progress(seed: int, handover: bool, feasible: bool) -> None:
        print(json.dumps({"seed": seed, "handover": handover, "feasible": feasible}), flush=True)

    print(json.dumps(measure(a.n, mix, a.seed0, a.label, progress if a.progress else None)))


if __name__ == "__main__":
    main()

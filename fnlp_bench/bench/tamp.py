"""The planner table (paper §V-E): every method of the conflict-driven planner on a planning problem
set, per setting the goals solved, plan lengths, NLPs solved and time spent in conflict extraction,
total planning time, and the paper's numbers beside ours: :func:`run_tamp`, :func:`write_tamp`
(``leaderboard/<version>/tamp.{md,csv,json}``).

The soundness of pruning is counted too: ``verify`` pruned prefixes per setting (spread over every
run) are solved, each must be infeasible; and as many stored conflicts are solved again from
:data:`~fnlp_bench.plan.planner.RECHECK_RESTARTS` fresh starts, which counts the false conflicts
that passed the planner's check (footer of the table, ``conflict_recheck`` in the JSON).

``workers > 1`` plans the (goal, method) pairs in that many spawned processes, one BLAS and one
torch thread each (each loads the run's GNN once); every number but the times is the same as with
one process, and each time is that of one process on one core, as long as the machine has a free
core per worker.
"""

from __future__ import annotations

import csv
import io
import json
import multiprocessing as mp
import statistics
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Callable, Sequence

from fnlp_bench.core.actions import apply, initial_state, parse_actions
from fnlp_bench.core.goals import parse_goal
from fnlp_bench.core.scene import Scene
from fnlp_bench.errors import UserError
from fnlp_bench.plan import (GNN_METHODS, RECHECK_RESTARTS, plan, planner_method, planner_options, recheck_conflicts,
                             stored_conflicts, verify_pruned)
from fnlp_bench.plan.problems import SETTINGS, load_problems
from fnlp_bench.plan.search import TOP_ONLY, actions_from, check_grasp_modes
from fnlp_bench.solve import limit_blas_threads

__all__ = ["PAPER_TAMP", "TAMP_BUDGET_S", "run_tamp", "write_tamp", "first_feasible_lengths", "plan_disagreements", "search_rank"]

#: paper §V-E: (extraction time s, NLPs solved in extraction), summed over 10 goals per setting
PAPER_TAMP: dict[str, dict[str, tuple[float, int]]] = {
    "gnn+e": {"blocks": (8.33, 511), "robots": (9.83, 603), "actions": (63.9, 1979)},
    "expert": {"blocks": (24.2, 731), "robots": (38.7, 1116), "actions": (137.9, 2554)},
}


#: seconds per goal and method of a planner table (``fnlp-bench tamp`` and ``reproduce --tamp``): a
#: reporting limit, set so that no method is cut off on tamp-v2 (General 2 needs 425-433 s on
#: robots-08); 120 s and 300 s cut methods off (leaderboard/quick-v7/NOTES.md)
TAMP_BUDGET_S = 600.0
_WORKER_SCORER = None  # a worker process's GNN scorer (:func:`_init_worker`)


def _init_worker(run: str | None) -> None:
    global _WORKER_SCORER
    import torch  # lazy: a worker process sets its own torch threads

    limit_blas_threads()
    torch.set_num_threads(1)
    if run is not None:
        from fnlp_bench.plan.scoring import GNNScorer  # lazy: torch

        _WORKER_SCORER = GNNScorer(run)
        torch.set_num_threads(1)  # the run's config may ask for more


def _plan_one(p: dict, method: str, max_length: int, time_budget_s: float, seed: int, scorer=None,
              grasp_modes: Sequence[str] = TOP_ONLY, options: dict | None = None) -> dict:
    """One (problem, method): the plan summary (no conflicts) with id, setting and pruned samples."""
    scene = Scene.from_json(p["scene_json"])
    goal = parse_goal(p["goal"], scene)
    r = plan(scene, goal, method, scorer=_WORKER_SCORER if scorer is None else scorer, max_length=max_length,
             time_budget_s=time_budget_s, seed=seed, grasp_modes=grasp_modes, **planner_options(options))
    s = r.summary()
    s.pop("conflicts")
    s.update(id=p["id"], setting=p["setting"], pruned_samples=[list(x) for x in r.pruned_samples],
             conflict_samples=[[list(a), list(v)] for a, v in stored_conflicts(r)])
    return s


def run_tamp(run: Path | str | None, problems: str = "tamp-v2", methods: Sequence[str] = ("gnn+e", "expert"),
             *, limit: int | None = None, time_budget_s: float = TAMP_BUDGET_S, max_length: int = 10, verify: int = 50,
             seed: int = 0, root: Path | str = "datasets/problems", workers: int = 1,
             grasp_modes: Sequence[str] = TOP_ONLY, progress: Callable[[str], None] | None = None,
             options: dict | None = None) -> dict:
    """Plan every goal of ``problems`` with every method; per (setting, method) sums (module docstring).
    ``grasp_modes``: as :func:`~fnlp_bench.plan.plan`'s; ``options``: planner settings
    (:data:`~fnlp_bench.plan.PLANNER_OPTIONS`, recorded in the result as ``planner_options``)."""
    options = planner_options(options)
    ms = [planner_method(m) for m in methods]
    grasp_modes = check_grasp_modes(grasp_modes)
    if int(workers) < 1:
        raise UserError(f"workers must be >= 1, got {workers}")
    scorer = None
    gnn = any(m in GNN_METHODS for m in ms)
    if gnn:
        from fnlp_bench.plan.scoring import GNNScorer  # lazy: torch

        if run is None:
            raise UserError("the gnn methods need a trained GNN run; pass --run RUN_DIR")
        scorer = GNNScorer(run)  # also checks the run before any worker starts
    probs = load_problems(problems, root)
    t0 = time.perf_counter()
    tasks = [(p, m) for setting in SETTINGS for p in [q for q in probs if q["setting"] == setting][:limit]
             for m in ms]

    def report(s: dict) -> None:
        if progress is not None:
            progress(f"[tamp] {s['id']} {s['method']}: {s['status']} length {s['length']}, {s['extraction_nlps']} "
                     f"extraction NLPs, {s['extraction_time_s']:.1f} s extraction, {s['total_time_s']:.1f} s total")

    done: dict[int, dict] = {}
    if int(workers) == 1:
        for i, (p, m) in enumerate(tasks):
            done[i] = _plan_one(p, m, max_length, time_budget_s, seed, scorer, grasp_modes, options)
            report(done[i])
    else:
        with ProcessPoolExecutor(max_workers=int(workers), mp_context=mp.get_context("spawn"),
                                 initializer=_init_worker, initargs=(str(run) if gnn else None,)) as ex:
            futs = {ex.submit(_plan_one, p, m, max_length, time_budget_s, seed, None, grasp_modes, options): i
                    for i, (p, m) in enumerate(tasks)}
            for f in as_completed(futs):
                done[futs[f]] = f.result()
                report(done[futs[f]])
    per_goal: list[dict] = []
    samples: dict[str, list] = {s: [] for s in SETTINGS}
    stored: dict[str, list] = {s: [] for s in SETTINGS}
    for i, (p, _) in enumerate(tasks):
        s = done[i]
        samples[p["setting"]].extend((p["scene_json"], tuple(x)) for x in s.pop("pruned_samples"))
        stored[p["setting"]].extend((p["scene_json"], (tuple(a), tuple(v))) for a, v in s.pop("conflict_samples"))
        per_goal.append(s)
    rows = []
    for setting in SETTINGS:
        for m in ms:
            its = [g for g in per_goal if g["setting"] == setting and g["method"] == m]
            if not its:
                continue
            solved = [g for g in its if g["status"] == "plan"]
            paper = PAPER_TAMP.get(m, {}).get(setting)
            rows.append({
                "setting": setting, "method": m, "goals": len(its), "solved": len(solved),
                "no_plan": sum(g["status"] == "no-plan" for g in its),
                "budget": sum(g["status"] == "budget" for g in its),
                "plan_lengths": [g["length"] for g in its],
                "extraction_nlps": int(sum(g["extraction_nlps"] for g in its)),
                "extraction_time_s": float(sum(g["extraction_time_s"] for g in its)),
                # the planner's restart check of each conflict, inside extraction (0 in older records)
                "verification_nlps": int(sum(g.get("verification_nlps", 0) for g in its)),
                "verification_time_s": float(sum(g.get("verification_time_s", 0.0) for g in its)),
                "conflicts_refuted": int(sum(g.get("conflicts_refuted", 0) for g in its)),
                "total_time_s": float(sum(g["total_time_s"] for g in its)),
                "median_total_time_s": float(statistics.median(g["total_time_s"] for g in its)),
                "candidates_solved": int(sum(g["candidates_solved"] for g in its)),
                "candidates_pruned": int(sum(g["candidates_pruned"] + g["prefixes_pruned"] for g in its)),
                "paper_extraction_time_s": None if paper is None else paper[0],
                "paper_extraction_nlps": None if paper is None else paper[1],
            })
    disagreements = plan_disagreements(per_goal, probs)
    soundness = _spread_check(samples, verify_pruned, verify, seed)
    recheck = _spread_check(stored, recheck_conflicts, verify, seed)
    from fnlp_bench.bench.table3 import model_checksum  # bench-level sibling; lazy keeps imports light

    return {"problems": problems, "run": None if run is None else str(run),
            "gnn_model_sha256": None if run is None else model_checksum(run), "methods": ms, "limit": limit,
            "workers": int(workers), "grasp_modes": list(grasp_modes), "time_budget_s": time_budget_s,
            "planner_options": options,
            "max_length": max_length, "rows": rows, "per_goal": per_goal,
            "disagreements": disagreements, "soundness": soundness, "conflict_recheck": recheck,
            "wall_time_s": time.perf_counter() - t0}


def _spread_check(samples: dict[str, list], check: Callable, n: int, seed: int) -> dict[str, dict]:
    """Per setting, ``check(scene, items, n=..., seed=)`` on about ``n`` of its ``(scene_json, item)``
    samples, spread evenly over its scenes; the counts summed (``checked``, ``infeasible``,
    ``feasible``)."""
    out = {}
    for setting, smp in samples.items():
        tot = {"checked": 0, "infeasible": 0, "feasible": []}
        by_scene: dict[str, list] = {}
        for sj, item in smp:
            by_scene.setdefault(sj, []).append(item)
        per = max(1, n // len(by_scene)) if by_scene else 0
        for sj, items in by_scene.items():
            v = check(Scene.from_json(sj), items, n=per, seed=seed)
            tot["checked"] += v["checked"]
            tot["infeasible"] += v["infeasible"]
            tot["feasible"] += v["feasible"]
        out[setting] = tot
    return out


def search_rank(scene: Scene, goal, plan_text: Sequence[str], grasp_modes: Sequence[str] = TOP_ONLY) -> tuple[int, ...]:
    """Where a plan comes in the planner's candidate order: (length, then per step the index of its
    action among :func:`~fnlp_bench.plan.search.actions_from` of the state before it), so that a
    smaller rank is a candidate the search yields earlier."""
    acts = parse_actions("\n".join(plan_text), scene)
    state, rank = initial_state(scene), [len(acts)]
    for a in acts:
        rank.append(actions_from(state, scene, goal, grasp_modes).index(a))
        state = apply(state, a, scene)
    return tuple(rank)


def plan_disagreements(per_goal: Sequence[dict], problems: Sequence[dict]) -> list[dict]:
    """Goals whose methods' plans differ, and why: ``{"id", "plans", "first": methods with the
    earliest plan in search order, "why": {method: "budget" | "no-plan" | "later"}}``.  Every plan is
    PyBullet-checked, so a method whose plan is ``later`` refuted an earlier, feasible candidate: a
    solver miss (an infeasible verdict on a feasible subgraph) stored as a conflict (docs/planning.md)."""
    by_id = {p["id"]: p for p in problems}
    out = []
    for pid in dict.fromkeys(g["id"] for g in per_goal):
        its = [g for g in per_goal if g["id"] == pid]
        plans = {g["method"]: g["plan"] for g in its}
        if len({json.dumps(v) for v in plans.values()}) <= 1:
            continue
        scene = Scene.from_json(by_id[pid]["scene_json"])
        goal = parse_goal(by_id[pid]["goal"], scene)
        modes = {g["method"]: g.get("grasp_modes", TOP_ONLY) for g in its}
        ranks = {m: search_rank(scene, goal, p, modes[m]) for m, p in plans.items() if p is not None}
        best = min(ranks.values()) if ranks else None
        why = {}
        for g in its:
            m = g["method"]
            if m not in ranks:
                why[m] = g["status"]
            elif ranks[m] != best:
                why[m] = "later"
        out.append({"id": pid, "plans": plans, "first": sorted(m for m, r in ranks.items() if r == best), "why": why})
    return out


def first_feasible_lengths(result: dict) -> dict[str, int | None]:
    """Per problem id, the length of the first feasible plan a :func:`run_tamp` result measured: the
    shortest plan any method found (every shorter candidate was refuted); ``None`` when every method
    proved "no plan up to max_length".  Problems where no method finished are left out (for
    :func:`fnlp_bench.plan.problems.record_lengths`)."""
    out: dict[str, int | None] = {}
    for pid in dict.fromkeys(g["id"] for g in result["per_goal"]):
        its = [g for g in result["per_goal"] if g["id"] == pid]
        found = [g["length"] for g in its if g["status"] == "plan"]
        if found:
            out[pid] = min(found)
        elif all(g["status"] == "no-plan" for g in its):
            out[pid] = None
    return out


def _version(result: dict) -> str:
    run = result.get("run")
    if run:
        try:
            m = json.loads((Path(run) / "metrics.json").read_text())
            d = Path(str(m.get("data_dir", ""))).name
            if d:
                return d
        except (OSError, ValueError):
            pass
    return "local"


def write_tamp(result: dict, out_root: Path | str = "leaderboard", version: str | None = None) -> list[Path]:
    """``<out_root>/<version>/tamp.{json,csv,md}``; ``version`` defaults to the run's dataset name."""
    d = Path(out_root) / (version or _version(result))
    d.mkdir(parents=True, exist_ok=True)
    pj, pc, pm = d / "tamp.json", d / "tamp.csv", d / "tamp.md"
    pj.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    cols = ["setting", "method", "goals", "solved", "extraction_nlps", "extraction_time_s", "verification_nlps",
            "verification_time_s", "conflicts_refuted", "total_time_s",
            "median_total_time_s", "candidates_solved", "candidates_pruned", "paper_extraction_nlps",
            "paper_extraction_time_s"]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols)
    for r in result["rows"]:
        w.writerow([r.get(c, 0) for c in cols])
    pc.write_text(buf.getvalue())

    def f(x, nd=1):
        return "–" if x is None else f"{x:.{nd}f}"

    lines = [f"# Planner table (paper §V-E): problems `{result['problems']}`, GNN run `{result['run']}`", "",
             "| setting | method | goals | solved | plan lengths | extraction NLPs (paper) | extraction time s (paper) "
             "| of which verification s | total time s | median s/goal |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        lines.append(f"| {r['setting']} | {r['method']} | {r['goals']} | {r['solved']} | "
                     f"{' '.join('–' if x is None else str(x) for x in r['plan_lengths'])} | "
                     f"{r['extraction_nlps']} ({f(r['paper_extraction_nlps'], 0)}) | "
                     f"{f(r['extraction_time_s'])} ({f(r['paper_extraction_time_s'], 2)}) | "
                     f"{f(r.get('verification_time_s', 0.0))} | {f(r['total_time_s'])} | "
                     f"{f(r['median_total_time_s'])} |")
    snd = result["soundness"]
    chk = sum(v["checked"] for v in snd.values())
    inf = sum(v["infeasible"] for v in snd.values())
    per_setting = ", ".join(f"{k}: {v['infeasible']}/{v['checked']}" for k, v in snd.items())
    lines += ["", "Extraction time includes the planner's check of every conflict before it is stored "
              "(\"of which verification\": fresh starts, the same rule for every method; docs/planning.md).",
              f"Soundness of pruning: {inf} of {chk} pruned prefixes solved are infeasible ({per_setting}).",
              *_recheck_line(result),
              f"Goals where the methods' plans differ: {len(result['disagreements'])}"
              + ("" if not result["disagreements"] else
                 " (" + "; ".join(f"{x['id']}: " + ", ".join(f"{m} {w}" for m, w in x.get("why", {}).items())
                                  for x in result["disagreements"])
                 + ").  Every plan found is PyBullet-checked, so \"later\" (a plan after another method's in search "
                 "order) means that method refuted a feasible candidate: a solver miss stored as a conflict") + ".",
              f"Per-goal time budget {result['time_budget_s']} s, max length {result['max_length']}"
              + (f", first {result['limit']} goals per setting" if result["limit"] else "") + "."]
    pm.write_text("\n".join(lines) + "\n")
    return [pj, pc, pm]


def _recheck_line(result: dict) -> list[str]:
    """The footer line of the stored-conflict recheck (none for tables made before it)."""
    rc = result.get("conflict_recheck")
    if not rc:
        return []
    chk = sum(v["checked"] for v in rc.values())
    bad = sum(len(v["feasible"]) for v in rc.values())
    per = ", ".join(f"{k}: {len(v['feasible'])}/{v['checked']}" for k, v in rc.items())
    return [f"Stored conflicts solved again from {RECHECK_RESTARTS} fresh starts: {bad} of {chk} solve, i.e. were "
            f"false conflicts that passed the planner's check ({per})."]

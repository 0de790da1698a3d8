"""Versioned planning problem sets (paper §V-E: 10 goals per setting): the registry
:data:`PROBLEM_SETS`, the deterministic generator :func:`make_problems` and the JSON files under
``datasets/problems/<name>/`` (:func:`write_problems`, :func:`load_problems`).

Scenes are drawn with :func:`fnlp_bench.core.random_scene` like the +Blocks (5 blocks), +Robots
(3 robots) and +Actions (2 robots, 3 blocks; goals of 8-10 actions) splits.  Goals are chosen so
that the shortest symbolic plan is usually NOT geometrically feasible: a goal block whose nearest
robot cannot reach the goal pad (:data:`fnlp_bench.core.robot.MAX_REACH` from its base), and for
+Actions a tower on a pad that the robot nearest to the bottom block cannot reach.  Each problem
records ``first_feasible_length``: the length of the first feasible plan, once a planner run has
measured it (``None`` until then; :func:`record_lengths`).

``tamp-v1`` stops there, and most of its shortest plans turned out feasible (another robot reaches
both ends).  ``tamp-v2`` keeps a drawn problem only when its shortest symbolic plan is *refuted*:
every candidate of the shortest length that has candidates (:class:`~fnlp_bench.plan.search.CandidateSearch`,
at most :data:`MAX_REFUTED_CANDIDATES`) is solved as the planner solves it and found infeasible
(:func:`shortest_refuted`), so a planner must learn conflicts to get past that length.  Each
problem records ``shortest_length`` and ``shortest_candidates``; ``rejected`` counts the draws
dropped on the way (in the file's header).  Drawing it solves NLPs (minutes), so the committed
file is what the tables read.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fnlp_bench.core.actions import initial_state
from fnlp_bench.core.goals import Goal, parse_goal
from fnlp_bench.core.robot import MAX_REACH
from fnlp_bench.core.sampling import random_scene
from fnlp_bench.core.scene import Scene
from fnlp_bench.errors import UserError, suggest
from fnlp_bench.nlp import build_nlp
from fnlp_bench.plan.search import CandidateSearch, lower_bound
from fnlp_bench.solve import DEFAULT_RESTARTS, solve

__all__ = ["ProblemSetSpec", "PROBLEM_SETS", "SETTINGS", "make_problems", "write_problems", "load_problems",
           "problems_dir", "record_lengths", "shortest_refuted", "MAX_REFUTED_CANDIDATES"]

FORMAT = "fnlp-bench-problems/1"
#: setting -> (robots, blocks, obstacles, goal kind)
SETTINGS: dict[str, tuple[int, int, int, str]] = {
    "blocks": (2, 5, 2, "pair"),
    "robots": (3, 3, 2, "pair"),
    "actions": (2, 3, 2, "tower"),
}


#: at most this many shortest candidates are solved to refute a drawn problem (more: rejected)
MAX_REFUTED_CANDIDATES = 40
#: lengths past the symbolic lower bound searched for the shortest candidates
SHORTEST_SLACK = 2


@dataclass(frozen=True)
class ProblemSetSpec:
    name: str
    n_per_setting: int
    seed: int
    note: str
    base: str | None = None  #: a smaller set: the first ``n_per_setting`` goals per setting of ``base``
    refuted: bool = False  #: keep a draw only if its shortest symbolic plan is refuted (module docstring)


#: the registry; append only (a name's problems never change)
PROBLEM_SETS: dict[str, ProblemSetSpec] = {
    "tamp-v1": ProblemSetSpec("tamp-v1", 10, 0, "10 goals per setting, as the paper"),
    "tamp-mini-v1": ProblemSetSpec("tamp-mini-v1", 2, 0, "the first 2 goals per setting of tamp-v1 (a smoke run)",
                                   base="tamp-v1"),
    "tamp-v2": ProblemSetSpec("tamp-v2", 10, 1, "10 goals per setting whose shortest symbolic plan is refuted",
                              refuted=True),
    "tamp-mini-v2": ProblemSetSpec("tamp-mini-v2", 2, 1, "the first 2 goals per setting of tamp-v2 (a smoke run)",
                                   base="tamp-v2", refuted=True),
    "tamp-val-v1": ProblemSetSpec("tamp-val-v1", 5, 2, "5 goals per setting drawn as tamp-v2 with another root seed: "
                                  "the validation set on which planner settings are chosen (never a result)",
                                  refuted=True),
}


def _spec(name: str) -> ProblemSetSpec:
    if name not in PROBLEM_SETS:
        raise UserError(f"unknown problem set {name!r}{suggest(name, PROBLEM_SETS)}; use one of "
                        f"{', '.join(PROBLEM_SETS)}")
    return PROBLEM_SETS[name]


def _dist(scene: Scene, robot: str, x: float, y: float) -> float:
    r = scene.robot(robot)
    return math.hypot(r.x - x, r.y - y)


def _nearest_robot(scene: Scene, x: float, y: float) -> str:
    return min(scene.robot_names, key=lambda r: _dist(scene, r, x, y))


def _hard_pad(scene: Scene, obj: str) -> str | None:
    """A pad out of reach of the robot nearest to ``obj``'s start (None: every pad is in reach)."""
    ox, oy = scene.object_start_world(obj)[:2]
    near = _nearest_robot(scene, ox, oy)
    pads = [t for t in scene.tables[1:] if _dist(scene, near, t.x, t.y) > 0.8 * MAX_REACH]
    return None if not pads else max(pads, key=lambda t: _dist(scene, near, t.x, t.y)).name


def _goal(scene: Scene, kind: str, rng: np.random.Generator) -> str | None:
    blocks = [o.name for o in scene.objects if o.kind == "block"]
    order = [blocks[i] for i in rng.permutation(len(blocks))]
    if kind == "pair":
        for b in order:
            pad = _hard_pad(scene, b)
            if pad is not None:
                other = next(x for x in order if x != b)
                return f"on {b} {pad}, on {other} {b}"
        return None
    for b in order:  # tower of every block on a pad the bottom block's nearest robot cannot reach
        pad = _hard_pad(scene, b)
        if pad is not None:
            rest = [x for x in order if x != b]
            return f"tower {b} {' '.join(rest)} on {pad}"
    return None


def shortest_refuted(scene: Scene, goal: Goal, *, max_candidates: int = MAX_REFUTED_CANDIDATES,
                     seed: int = 0, restarts: int = DEFAULT_RESTARTS) -> tuple[int, int] | None:
    """``(L, n)`` when every one of the ``n`` candidates of the shortest length ``L`` that has any
    (searched up to the symbolic lower bound + :data:`SHORTEST_SLACK`) is infeasible, solved as the
    planner solves a candidate; None when one is feasible, there are more than ``max_candidates``,
    or there is none."""
    L0 = lower_bound(goal, initial_state(scene))
    cands: list = []
    for c in CandidateSearch(scene, goal, max_length=L0 + SHORTEST_SLACK).candidates():
        if cands and len(c) > len(cands[0]):
            break  # candidates come shortest first: the shortest length is complete
        cands.append(c)
        if len(cands) > max_candidates:
            return None
    if not cands:
        return None
    for c in cands:
        if solve(build_nlp(scene, c), restarts=restarts, seed=seed).feasible:
            return None
    return len(cands[0]), len(cands)


def make_problems(name: str, progress=None) -> list[dict]:
    """The problems of set ``name``: ``{"id", "setting", "scene_json", "goal", "first_feasible_length"}``
    (refuted sets add ``shortest_length``, ``shortest_candidates``, ``rejected_before``: draws
    dropped since the previous problem of its setting).  ``progress(str)`` reports refuted sets' draws."""
    spec = _spec(name)
    base = PROBLEM_SETS[spec.base] if spec.base else spec
    out = []
    for k, (setting, (robots, blocks, obstacles, kind)) in enumerate(SETTINGS.items()):
        rng = np.random.default_rng([base.seed, k])
        found = rejected = 0
        while found < spec.n_per_setting:
            scene = random_scene(rng, n_robots=robots, n_blocks=blocks, n_obstacles=obstacles)
            goal = _goal(scene, kind, rng)
            if goal is None:
                continue
            g = parse_goal(goal, scene)
            extra = {}
            if base.refuted:
                ref = shortest_refuted(scene, g)
                if progress is not None:
                    progress(f"[problems] {setting} draw: {goal!r} -> {'refuted at %d (%d candidates)' % ref if ref else 'rejected'}")
                if ref is None:
                    rejected += 1
                    continue
                extra = {"shortest_length": ref[0], "shortest_candidates": ref[1], "rejected_before": rejected}
                rejected = 0
            out.append({"id": f"{setting}-{found:02d}", "setting": setting, "scene_json": scene.to_json(indent=None),
                        "goal": goal, "first_feasible_length": None, **extra})
            found += 1
    return out


def problems_dir(root: Path | str, name: str) -> Path:
    return Path(root) / name


def write_problems(name: str, root: Path | str = "datasets/problems") -> Path:
    """Write ``<root>/<name>/problems.json`` (and keep recorded lengths of an existing file)."""
    spec = _spec(name)
    d = problems_dir(root, name)
    d.mkdir(parents=True, exist_ok=True)
    path = d / "problems.json"
    probs = make_problems(name)
    if path.is_file():
        old = {p["id"]: p for p in json.loads(path.read_text())["problems"]}
        for p in probs:
            was = old.get(p["id"])
            if was is not None and (was["goal"], was["scene_json"]) == (p["goal"], p["scene_json"]):
                p["first_feasible_length"] = was.get("first_feasible_length")
                if "measured_max_length" in was:
                    p["measured_max_length"] = was["measured_max_length"]
    doc = {"format": FORMAT, "name": name, "seed": spec.seed, "n_per_setting": spec.n_per_setting,
           "note": spec.note, "problems": probs}
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def load_problems(name: str, root: Path | str = "datasets/problems") -> list[dict]:
    """The problems of set ``name`` (from its file if written, else generated)."""
    path = problems_dir(root, name) / "problems.json"
    if not path.is_file():
        return make_problems(name)
    doc = json.loads(path.read_text())
    if doc.get("format") != FORMAT:
        raise UserError(f"{path}: not a {FORMAT} file; rewrite it with fnlp_bench.plan.problems.write_problems")
    return doc["problems"]


def record_lengths(name: str, lengths: dict[str, int | None], root: Path | str = "datasets/problems",
                   max_length: int | None = None) -> Path:
    """Store measured first-feasible plan lengths (``{problem id: length}``, ``None``: no plan up to
    ``max_length``, proved) in the set's file (written first if missing: drawing a refuted set
    solves NLPs); a measured problem gets ``"measured_max_length"``."""
    path = problems_dir(root, name) / "problems.json"
    if not path.is_file():
        write_problems(name, root)
    doc = json.loads(path.read_text())
    for p in doc["problems"]:
        if p["id"] in lengths:
            p["first_feasible_length"] = lengths[p["id"]]
            p["measured_max_length"] = max_length
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path

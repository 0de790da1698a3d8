"""Fuzz the command line (hypothesis): any scene JSON and action text gives JSON or one ``error:`` line.

Scene files are a valid random scene with one part replaced, deleted or added (wrong types, missing
keys, huge / NaN / inf numbers, unicode, nesting), or raw text, deep nesting and bytes that are not
UTF-8; action files mix valid lines with garbage tokens.  Every run goes in-process through
typer's CliRunner, hence through the CLI's one error handler, and must end with exit 0 and a JSON
object on stdout, or exit 2 with exactly one ``error:`` line on stderr and nothing on stdout; an
internal error (exit 1) or a traceback fails.  Deterministic (``derandomize``) and bounded.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from fnlp_bench.cli import app
from fnlp_bench.core import format_actions, instance

SETTINGS = dict(derandomize=True, deadline=None, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

_SCENE, _ACTIONS = instance(np.random.default_rng(0), robots=2, blocks=2, obstacles=1, length=2)
BASE_SCENE: dict = json.loads(_SCENE.to_json())
BASE_ACTIONS: str = format_actions(_ACTIONS)
NAMES = [t["name"] for t in BASE_SCENE["tables"]] + [r["name"] for r in BASE_SCENE["robots"]] + \
        [o["name"] for o in BASE_SCENE["objects"]]

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.sampled_from([10 ** 400, -(10 ** 400), 1e308, 1e15, -1e15, 0, -0.0, 1e-320]),
)
leaves = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=8))
json_values = st.recursive(leaves, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                           st.dictionaries(st.text(max_size=6), inner, max_size=4)),
                           max_leaves=12)


@st.composite
def mutated_scene(draw) -> str:
    """The base scene with one node replaced, removed or given an extra key (JSON text, NaN allowed)."""
    d = json.loads(json.dumps(BASE_SCENE))
    node, key = d, None
    for _ in range(draw(st.integers(1, 5))):  # walk down a random path (depth 3 reaches a number)
        if isinstance(node, dict) and node:
            k = draw(st.sampled_from(sorted(node)))
        elif isinstance(node, list) and node:
            k = draw(st.integers(0, len(node) - 1))
        else:
            break
        if not isinstance(node[k], (dict, list)):
            key = k
            break
        node, key = node[k], None
    op = draw(st.sampled_from(["replace", "delete", "add"]))
    if key is None:
        if isinstance(node, dict) and node:
            key = draw(st.sampled_from(sorted(node)))
        elif isinstance(node, list) and node:
            key = draw(st.integers(0, len(node) - 1))
        else:
            op = "add"
    if op == "replace":
        node[key] = draw(json_values)
    elif op == "delete":
        del node[key]
    elif isinstance(node, dict):
        node[draw(st.text(max_size=6))] = draw(json_values)
    else:
        node.append(draw(json_values))
    return json.dumps(d, allow_nan=True)


@st.composite
def scene_with_bad_number(draw) -> str:
    """The base scene with one number of one entity replaced by any number (huge, NaN, inf, negative)."""
    d = json.loads(json.dumps(BASE_SCENE))
    kind = draw(st.sampled_from(["tables", "robots", "objects"]))
    ent = d[kind][draw(st.integers(0, len(d[kind]) - 1))]
    field = draw(st.sampled_from(sorted(k for k, v in ent.items() if isinstance(v, (int, float, list)))))
    if isinstance(ent[field], list):
        ent[field][draw(st.integers(0, len(ent[field]) - 1))] = draw(numbers)
    else:
        ent[field] = draw(numbers)
    return json.dumps(d, allow_nan=True)


scene_texts = st.one_of(
    mutated_scene(),
    scene_with_bad_number(),
    st.just(json.dumps(BASE_SCENE)),
    st.builds(lambda n: "[" * n + "]" * n, st.integers(1, 200_000)),
    st.builds(lambda n: '{"tables": ' * n + "1" + "}" * n, st.integers(1, 100_000)),
    st.text(max_size=40),
    st.builds(lambda v: json.dumps(v, allow_nan=True), json_values),
)
scene_files = st.one_of(scene_texts.map(lambda t: t.encode("utf-8", "surrogatepass")),
                        st.binary(max_size=40).map(lambda b: b"\xff" + b))

tokens = st.one_of(st.sampled_from(["pick", "place", "handover", "push", *NAMES, "#", "r9", "b9"]),
                   st.text(min_size=1, max_size=6))
garbage_line = st.lists(tokens, min_size=0, max_size=5).map(" ".join)
action_texts = st.one_of(
    st.just(BASE_ACTIONS),
    st.lists(st.one_of(st.sampled_from(BASE_ACTIONS.splitlines()), garbage_line), min_size=0, max_size=3)
    .map("\n".join),
)


def check_result(args: list[str]) -> None:
    r = CliRunner().invoke(app, args)
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, (args, r.stderr)
    if r.exit_code == 0:
        assert isinstance(json.loads(r.stdout), dict), r.stdout
        return
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 2, (args, r.exit_code, r.stderr, r.exception)
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert r.stdout == "", r.stdout


@settings(max_examples=60, **SETTINGS)
@given(scene=scene_files, actions=action_texts)
def test_solve_gives_json_or_one_error_line(scene: bytes, actions: str):
    with tempfile.TemporaryDirectory() as tmp:
        sp, ap = Path(tmp) / "scene.json", Path(tmp) / "actions.txt"
        sp.write_bytes(scene)
        ap.write_bytes(actions.encode("utf-8", "surrogatepass"))
        check_result(["solve", "--scene", str(sp), "--actions", str(ap), "--restarts", "1", "--no-check"])


@settings(max_examples=20, **SETTINGS)
@given(scene=scene_files)
def test_render_validation_gives_an_image_or_one_error_line(scene: bytes):
    with tempfile.TemporaryDirectory() as tmp:
        sp, out = Path(tmp) / "scene.json", Path(tmp) / "x.png"
        sp.write_bytes(scene)
        check_result(["render", "--scene", str(sp), "--out", str(out), "--width", "16", "--height", "16",
                      "--no-labels"])
        assert sorted(p.name for p in Path(tmp).iterdir()) in (["scene.json"], ["scene.json", "x.png"])


@settings(max_examples=12, **SETTINGS)
@given(robots=st.integers(1, 3), blocks=st.integers(1, 4), obstacles=st.integers(0, 3), length=st.integers(2, 7),
       seed=st.integers(0, 2 ** 32))
def test_random_instances_solve_or_one_error_line(robots: int, blocks: int, obstacles: int, length: int, seed: int):
    check_result(["solve", "--robots", str(robots), "--blocks", str(blocks), "--obstacles", str(obstacles),
                  "--actions-len", str(length), "--seed", str(seed), "--restarts", "1", "--no-check"])

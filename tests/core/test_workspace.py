"""The workspace bounds (fnlp_bench.core.limits) and the O(n log n) start-overlap checks of Scene.validate."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fnlp_bench.core import limits as lim
from fnlp_bench.core import parse_actions
from fnlp_bench.core.geometry import rect_circle_distance, rects_overlap
from fnlp_bench.core.sampling import random_scene, random_sequence
from fnlp_bench.core.scene import ROBOT_BASE_RADIUS, Object, Robot, Scene, Table, _box_pairs, _aabbs
from fnlp_bench.errors import UserError


def _scene() -> Scene:
    return random_scene(0, n_robots=2, n_blocks=3, n_obstacles=1, n_pads=2)


def _shifted(s: Scene, d: float) -> Scene:
    return dataclasses.replace(
        s, tables=tuple(dataclasses.replace(t, x=t.x + d, y=t.y + d) for t in s.tables),
        robots=tuple(dataclasses.replace(r, x=r.x + d, y=r.y + d) for r in s.robots))


@pytest.mark.parametrize("d", [1e4, 1e8, 1e15, 1e300])
def test_shifted_scene_is_refused_naming_the_workspace(d):
    with pytest.raises(UserError, match=r"scene\.tables\[0\]\.x \('table'\): .* outside the workspace \(\|x\| <= 10 m"):
        _shifted(_scene(), d).validate()


def test_inside_the_workspace_is_accepted():
    _shifted(_scene(), 5.0).validate()  # the whole scene 7 m from the origin


@pytest.mark.parametrize("field, value, pattern", [
    ("top_z", 11.0, r"scene\.tables\[0\]\.top_z \('table'\): 11 is outside the workspace \(\|top_z\| <= 10 m"),
    ("yaw", 1e6, r"scene\.tables\[0\]\.yaw \('table'\): 1e\+06 is outside the workspace \(\|yaw\| <= 100 rad"),
    ("size", (25.0, 1.0, 0.1), r"scene\.tables\[0\]\.size \('table'\): .*outside the workspace's \[0\.001, 20\] m"),
])
def test_table_field_bounds(field, value, pattern):
    s = _scene()
    bad = dataclasses.replace(s, tables=(dataclasses.replace(s.tables[0], **{field: value}), *s.tables[1:]))
    with pytest.raises(UserError, match=pattern):
        bad.validate()


@pytest.mark.parametrize("size", [(3.0, 0.1, 0.1), (0.0005, 0.1, 0.1)])
def test_object_size_bounds(size):
    s = _scene()
    o = dataclasses.replace(s.objects[0], size=size)
    with pytest.raises(UserError, match=r"scene\.objects\[0\]\.size \('b0'\): .*outside the workspace's \[0\.001, 2\] m"):
        dataclasses.replace(s, objects=(o, *s.objects[1:])).validate()


def test_object_start_yaw_bound():
    s = _scene()
    o = dataclasses.replace(s.objects[0], start=(*s.objects[0].start[:2], -500.0))
    with pytest.raises(UserError, match=r"scene\.objects\[0\]\.start\[2\] \('b0'\): -500 is outside .*100 rad"):
        dataclasses.replace(s, objects=(o, *s.objects[1:])).validate()


@pytest.mark.parametrize("group, most", [("tables", lim.MAX_TABLES), ("robots", lim.MAX_ROBOTS),
                                         ("objects", lim.MAX_OBJECTS)])
def test_entity_counts_are_bounded(group, most):
    s = _scene()
    items = getattr(s, group)
    many = tuple(dataclasses.replace(items[0], name=f"x{i}") for i in range(most + 1))
    with pytest.raises(UserError, match=rf"scene\.{group}: {most + 1} entries, more than the workspace's limit "
                                        rf"of {most} \(core\.limits\.MAX_{group.upper()}"):
        dataclasses.replace(s, **{group: many}).validate()


def test_sequence_length_is_bounded_in_text_and_random_sequences():
    s = _scene()
    ok = "\n".join(["pick r0 b0", "place r0 b0 table"] * (lim.MAX_ACTIONS // 2))
    assert len(parse_actions(ok, s)) == lim.MAX_ACTIONS
    with pytest.raises(UserError, match=rf"{lim.MAX_ACTIONS + 1} actions, more than the workspace's limit of "
                                        rf"{lim.MAX_ACTIONS} \(core\.limits\.MAX_ACTIONS"):
        parse_actions(ok + "\n# a comment\n\npick r0 b0\n", s)
    with pytest.raises(UserError, match=r"random sequence length: 100000 actions, more than"):
        random_sequence(s, 100000, np.random.default_rng(0))


@pytest.mark.parametrize("w, h", [(100000, 100000), (lim.MAX_RENDER_SIDE + 1, 16), (16, 0)])
def test_render_size_is_refused(tmp_path, w, h):
    from fnlp_bench.core.world import BulletWorld

    with BulletWorld(_scene()) as world, pytest.raises(UserError, match=r"render (width|height) -?\d+: expected "
                                                                        rf"1\.\.{lim.MAX_RENDER_SIDE} pixels"):
        world.render(tmp_path / "x.png", width=w, height=h)
    assert not (tmp_path / "x.png").exists()


# ----------------------------------------------------------------------------------------
# O(n log n) overlap checks == the plain pairwise scan
# ----------------------------------------------------------------------------------------
def _pairwise_reference(self: Scene) -> None:
    """The O(n^2) start-overlap checks that Scene.validate used before the sweep (verbatim)."""
    def overlap(a, b):
        return min(a[1], b[1]) - max(a[0], b[0]) > 1e-9

    fps = [self.object_start_footprint(o.name) for o in self.objects]
    zr = [(self.table(o.parent).top_z, self.table(o.parent).top_z + o.size[2]) for o in self.objects]
    for i, a in enumerate(self.objects):
        for j in range(i + 1, len(self.objects)):
            b = self.objects[j]
            if overlap(zr[i], zr[j]) and rects_overlap(fps[i], fps[j]):
                raise UserError(f"scene.objects[{j}] ({b.name!r}) overlaps {a.name!r} at the start; "
                                "move one of them so their footprints are disjoint")
        for t in self.tables:
            if t.name != a.parent and overlap(zr[i], t.z_range()) and rects_overlap(fps[i], t.footprint()):
                raise UserError(f"scene.objects[{i}] ({a.name!r}) intersects table {t.name!r} at the start; "
                                f"move it off {t.name!r} or set its parent to {t.name!r}")
        for r in self.robots:
            if overlap(zr[i], (r.z, r.z + 0.1)) and rect_circle_distance(fps[i], r.x, r.y) < ROBOT_BASE_RADIUS:
                raise UserError(f"scene.objects[{i}] ({a.name!r}) overlaps the base of robot {r.name!r} "
                                f"(keep it > {ROBOT_BASE_RADIUS:g} m from ({r.x:g}, {r.y:g})); move it")


def _verdict(f, scene: Scene) -> str | None:
    try:
        f(scene)
    except UserError as e:
        return str(e)
    return None


def _random_layout(rng: np.random.Generator, n: int, mode: str) -> Scene:
    """A table, two pads, two robots and ``n`` boxes: random (overlaps likely), on a grid of touching
    or nearly touching cells (edge cases of 'touching is not overlap'), or rotated grids."""
    table = Table("table", 0.0, 0.0, float(rng.uniform(-0.3, 0.3)), (2.3, 1.24, 0.1), 0.6)
    pads = (Table("pad0", -0.7, 0.3, 0.3, (0.2, 0.2, 0.04), 0.64), Table("pad1", 0.6, -0.2, 0.0, (0.2, 0.2, 0.04), 0.64))
    robots = (Robot("r0", -0.4, -0.3, 0.6, math.pi / 2), Robot("r1", 0.4, -0.3, 0.6, math.pi / 2))
    objs = []
    for k in range(n):
        if mode == "random":
            size = tuple(float(v) for v in rng.uniform(0.02, 0.2, 3))
            start = (float(rng.uniform(-1.1, 1.1)), float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-math.pi, math.pi)))
        else:
            cell = 0.1
            i, j = k % 20, k // 20
            gap = {"touch": 0.0, "near": float(rng.choice([-1e-9, 1e-9, -1e-13, 1e-13, 1e-5, -1e-5]))}[mode]
            size = (cell + gap, cell, float(rng.uniform(0.05, 0.1)))
            yaw = float(rng.choice([0.0, math.pi / 2, math.pi, -math.pi / 2]))
            start = (-1.0 + cell * i, -0.55 + cell * j, yaw)
            if rng.random() < 0.05:  # a few dropped onto a neighbour
                start = (start[0] + float(rng.uniform(-0.05, 0.05)), start[1], float(rng.uniform(-1, 1)))
        objs.append(Object(f"o{k}", "block", size, "table", start))
    if mode == "random" and rng.random() < 0.5:  # an object on a pad, above the table's band
        objs.append(Object("p0", "block", (0.05, 0.05, 0.05), "pad0", (0.0, 0.0, 0.0)))
    return Scene((table, *pads), robots, tuple(objs))


@pytest.mark.parametrize("mode", ["random", "touch", "near"])
def test_sweep_gives_the_pairwise_verdicts(mode):
    rng = np.random.default_rng({"random": 0, "touch": 1, "near": 2}[mode])
    kinds = set()
    for trial in range(60):
        n = int(rng.integers(0, 12)) if mode == "random" else int(rng.integers(1, 120))
        s = _random_layout(rng, n, mode)
        want = _verdict(_pairwise_reference, s)
        assert _verdict(Scene._check_start_overlaps, s) == want, (mode, trial)
        kinds.add(None if want is None else want.split(") ", 1)[1].split(" ")[0])
    assert None in kinds and len(kinds) >= 2, kinds  # both verdicts occurred


def test_box_pairs_are_all_meeting_pairs():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(0, 80))
        fps = [(float(rng.uniform(-1, 1)), float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-3, 3)),
                float(rng.uniform(0.01, 0.3)), float(rng.uniform(0.01, 0.3))) for _ in range(n)]
        lo, hi = _aabbs(fps)
        brute = {(i, j) for i in range(n) for j in range(i + 1, n)
                 if np.all(lo[i] < hi[j] + 1e-6) and np.all(lo[j] < hi[i] + 1e-6)}
        assert set(_box_pairs(lo, hi)) == brute
        overlapping = {(i, j) for i in range(n) for j in range(i + 1, n) if rects_overlap(fps[i], fps[j])}
        assert overlapping <= brute  # every overlapping pair is a candidate


"""Tests for fnlp_bench.core.world (PyBullet DIRECT mode)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from fnlp_bench.errors import UserError
from fnlp_bench.core.scene import Object, Robot, Scene, Table
from fnlp_bench.core.sampling import random_scene
from fnlp_bench.core.world import BulletWorld, render_scene

HOME = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 2.0, -0.5])


def two_box_scene() -> Scene:
    table = Table("table", 0.0, 0.0, 0.0, (2.0, 1.0, 0.1), 0.6)
    robots = (Robot("r0", -0.6, -0.3, 0.6, math.pi / 2),)
    objects = (
        Object("a", "block", (0.06, 0.15, 0.09), "table", (0.0, 0.0, 0.0)),
        Object("b", "block", (0.06, 0.15, 0.09), "table", (0.3, 0.0, 0.0)),
        Object("c", "obstacle", (0.06, 0.3, 0.2), "table", (-0.3, 0.2, 0.3)),
    )
    return Scene((table,), robots, objects)


@pytest.mark.parametrize("seed", range(6))
def test_builds_random_scenes(seed):
    scene = random_scene(seed, n_robots=1 + seed % 3, n_blocks=2 + seed % 4, n_obstacles=seed % 3)
    with BulletWorld(scene) as w:
        assert set(w.body_ids) == set(scene.names)
        assert len(set(w.body_ids.values())) == len(scene.names)
        for o in scene.objects:
            np.testing.assert_allclose(w.object_pose(o.name), scene.object_start_world(o.name), atol=1e-6)
        for r in scene.robots:
            np.testing.assert_allclose(w.robot_q(r.name), HOME, atol=1e-9)
            # fingers open
            assert abs(w.client.getJointState(w.body_ids[r.name], 9)[0] - 0.04) < 1e-9
            assert abs(w.client.getJointState(w.body_ids[r.name], 10)[0] - 0.04) < 1e-9
            p, R = w.grasp_frame(r.name)
            assert p.shape == (3,) and R.shape == (3, 3)
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
            assert p[2] > scene.table("table").top_z


def test_two_worlds_are_independent():
    scene = two_box_scene()
    with BulletWorld(scene) as w1, BulletWorld(scene) as w2:
        assert w1.client._client != w2.client._client
        w1.set_object("a", (0.1, 0.2, 0.9, 0.5))
        np.testing.assert_allclose(w2.object_pose("a"), scene.object_start_world("a"), atol=1e-6)


def test_set_and_read_back_poses():
    scene = two_box_scene()
    with BulletWorld(scene) as w:
        pose = (0.1, -0.2, 0.85, 1.2)
        w.set_object("a", pose)
        pos, quat = w.client.getBasePositionAndOrientation(w.body_ids["a"])
        np.testing.assert_allclose(pos, pose[:3], atol=1e-9)
        np.testing.assert_allclose(w.client.getEulerFromQuaternion(quat), (0.0, 0.0, 1.2), atol=1e-7)
        q = np.array([0.3, -0.2, 0.1, -1.8, 0.2, 1.7, 0.4])
        w.set_state({"r0": q}, {"b": (0.4, 0.1, 0.7, -0.3)})
        np.testing.assert_allclose(w.robot_q("r0"), q, atol=1e-12)
        np.testing.assert_allclose(w.object_pose("b"), (0.4, 0.1, 0.7, -0.3), atol=1e-6)
        p0, _ = w.grasp_frame("r0")
        w.set_robot("r0", HOME)
        p1, _ = w.grasp_frame("r0")
        assert np.linalg.norm(p1 - p0) > 1e-3
        with pytest.raises(UserError, match="expected 7 finite joint angles"):
            w.set_robot("r0", [0.0] * 6)
        with pytest.raises(UserError, match="unknown robot 'r3'"):
            w.set_robot("r3", HOME)
        with pytest.raises(UserError, match=r"expected a pose \(x, y, z, yaw\)"):
            w.set_object("a", (0.0, 0.0, 0.0))
        with pytest.raises(UserError, match="did you mean 'a'"):
            w.set_object("aa", pose)


@pytest.mark.parametrize("gap", [0.0123, 0.05, 0.2])
def test_closest_distance_known_gap(gap):
    scene = two_box_scene()
    with BulletWorld(scene) as w:
        # boxes 0.06 wide in x, axis aligned, same height: centre spacing 0.06 + gap
        w.set_object("a", (0.0, 0.0, 0.9, 0.0))
        w.set_object("b", (0.06 + gap, 0.0, 0.9, 0.0))
        assert abs(w.closest_distance("a", "b") - gap) < 1e-4
        assert abs(w.closest_distance("b", "a") - gap) < 1e-4
        # far apart -> max_distance
        w.set_object("b", (0.8, 0.3, 1.5, 0.0))
        assert w.closest_distance("a", "b", max_distance=0.1) == 0.1


def test_closest_distance_penetration_and_robots():
    scene = random_scene(3, n_robots=2)
    with BulletWorld(scene) as w:
        w.set_object("b0", (0.0, 0.0, 0.9, 0.0))
        w.set_object("b1", (0.03, 0.0, 0.9, 0.0))  # 0.03 m overlap in x (sizes ~0.06)
        assert w.closest_distance("b0", "b1") < -0.01
        # robot vs robot at HOME: well separated, below max
        d = w.closest_distance("r0", "r1", max_distance=2.0)
        assert 0.05 < d < 2.0
        # an object put at the grasp frame touches the robot's fingers/hand
        p, _ = w.grasp_frame("r0")
        w.set_object("b2", (*p, 0.0))
        assert w.closest_distance("r0", "b2") < 0.01
        with pytest.raises(UserError):
            w.closest_distance("r0", "r0")


def test_render_png(tmp_path):
    scene = random_scene(1, n_robots=3)
    path = tmp_path / "scene.png"
    render_scene(scene, path, width=160, height=120)
    assert path.exists() and path.stat().st_size > 500
    img = np.asarray(Image.open(path))
    assert img.shape == (120, 160, 3)
    assert img.std() > 5.0
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20
    with BulletWorld(scene) as w:
        p2 = tmp_path / "sub" / "eye.png"
        w.render(p2, width=64, height=48, camera={"eye": (1.5, -1.5, 1.8), "target": (0, 0, 0.6)})
        assert np.asarray(Image.open(p2)).std() > 1.0
        with pytest.raises(UserError, match="unknown camera key"):
            w.render(p2, camera={"eyes": (0, 0, 1)})


# ---------------------------------------------------------------------------------------- labels and formats
def _numpy_projection(points, width, height, camera=None):
    """Pixel positions (u right, v down) of world points, computed here from PyBullet's own
    view / projection matrices (column-major, OpenGL) with numpy only."""
    import pybullet

    from fnlp_bench.core.world import DEFAULT_CAMERA

    cam = {**DEFAULT_CAMERA, **(camera or {})}
    if "eye" in cam:
        view = pybullet.computeViewMatrix(cam["eye"], cam["target"], cam.get("up", (0, 0, 1)))
    else:
        view = pybullet.computeViewMatrixFromYawPitchRoll(cam["target"], cam["distance"], cam["yaw"], cam["pitch"],
                                                          0.0, 2)
    proj = pybullet.computeProjectionMatrixFOV(cam["fov"], width / height, cam["near"], cam["far"])
    V = np.array(view, dtype=float).reshape(4, 4, order="F")
    P = np.array(proj, dtype=float).reshape(4, 4, order="F")
    out = []
    for p in np.atleast_2d(points):
        clip = P @ V @ np.append(p, 1.0)
        x, y = clip[:2] / clip[3]
        out.append(((x + 1) / 2 * width, (1 - y) / 2 * height))
    return np.array(out)


def label_scene() -> Scene:
    table = Table("table", 0.0, 0.0, 0.0, (2.0, 1.0, 0.1), 0.6)
    robots = (Robot("r0", -0.6, -0.3, 0.6, math.pi / 2),)
    objects = (Object("a", "block", (0.12, 0.12, 0.12), "table", (0.45, 0.15, 0.0)),
               Object("b", "block", (0.12, 0.12, 0.12), "table", (-0.2, 0.35, 0.0)))
    return Scene((table,), robots, objects)


@pytest.mark.parametrize("camera", [None, {"eye": (1.2, -1.6, 1.9), "target": (0.0, 0.0, 0.65)}])
def test_label_positions_are_the_renderers_projection(camera):
    from fnlp_bench.core.world import BLOCK_PALETTE

    scene = label_scene()
    W, H = 320, 240
    with BulletWorld(scene) as w:
        rgb, labels = w.snapshot(W, H, camera)
        anchors = {"r0": (-0.6, -0.3, 0.6), **{o: scene.object_start_world(o)[:3] for o in ("a", "b")}}
        assert [n for n, _, _ in labels] == ["r0", "a", "b"]
        uv = _numpy_projection(np.array(list(anchors.values())), W, H, camera)
        np.testing.assert_allclose(np.array([(u, v) for _, u, v in labels]), uv, atol=1e-6)
        # the same projection on the picture: a block's top-face centre is a pixel of its colour
        for k, name in enumerate(("a", "b")):
            x, y, z, _ = scene.object_start_world(name)
            (u, v), = _numpy_projection(np.array([[x, y, z + 0.06]]), W, H, camera)
            px = rgb[int(v), int(u)].astype(float)
            want = np.array(BLOCK_PALETTE[k][:3]) * 255
            cos = px @ want / (np.linalg.norm(px) * np.linalg.norm(want))
            assert cos > 0.97, (name, px, want)


def test_labels_are_drawn_at_the_projected_positions(tmp_path):
    scene = label_scene()
    W, H = 320, 240
    render_scene(scene, tmp_path / "plain.png", width=W, height=H)
    render_scene(scene, tmp_path / "labels.png", width=W, height=H, labels=True)
    plain = np.asarray(Image.open(tmp_path / "plain.png")).astype(int)
    lab = np.asarray(Image.open(tmp_path / "labels.png")).astype(int)
    changed = np.abs(plain - lab).sum(axis=2) > 0
    assert changed.any()
    anchors = np.array([(-0.6, -0.3, 0.6), scene.object_start_world("a")[:3], scene.object_start_world("b")[:3]])
    uv = _numpy_projection(anchors, W, H)
    vs, us = np.nonzero(changed)
    near = np.argmin(((us[:, None] + 0.5 - uv[None, :, 0]) ** 2 + (vs[:, None] + 0.5 - uv[None, :, 1]) ** 2), axis=1)
    for k, (u, v) in enumerate(uv):
        mine = near == k
        assert mine.sum() > 30  # a label's box and text
        u0, u1, v0, v1 = us[mine].min(), us[mine].max() + 1, vs[mine].min(), vs[mine].max() + 1
        assert abs((u0 + u1) / 2 - u) <= 2.0 and abs((v0 + v1) / 2 - v) <= 2.0, (k, (u0, u1, v0, v1), (u, v))
        assert u1 - u0 < 40 and v1 - v0 < 20  # only the label changed, nothing else
    # off by default in the API; --labels is the CLI's default (see test_render_command_*)
    render_scene(scene, tmp_path / "default.png", width=W, height=H)
    assert (tmp_path / "default.png").read_bytes() == (tmp_path / "plain.png").read_bytes()


def test_vector_formats_embed_the_pixels_and_the_labels_as_text(tmp_path):
    import re

    scene = label_scene()
    W, H = 200, 150
    with BulletWorld(scene) as w:
        rgb, labels = w.snapshot(W, H)
        for fmt in ("svg", "pdf"):
            w.render(tmp_path / f"a.{fmt}", W, H, labels=True)
            w.render(tmp_path / f"b.{fmt}", W, H, labels=True)
            assert (tmp_path / f"a.{fmt}").read_bytes() == (tmp_path / f"b.{fmt}").read_bytes()  # no time stamp
        w.render(tmp_path / "x.out", W, H, fmt="pdf")
        with pytest.raises(UserError, match="unknown image format 'jpg'"):
            w.render(tmp_path / "x.jpg", W, H, fmt="jpg")
    assert (tmp_path / "a.pdf").read_bytes()[:5] == b"%PDF-" and (tmp_path / "x.out").read_bytes()[:5] == b"%PDF-"
    svg = (tmp_path / "a.svg").read_text()
    assert svg.count("<image") == 1 and 'width="144pt"' in svg  # 200 px at 100 dpi = 2 in = 144 pt
    texts = re.findall(r'<text[^>]*\bx="([-0-9.]+)"[^>]*>([^<]+)<', svg)
    assert sorted(t.strip() for _, t in texts) == sorted(n for n, _, _ in labels)
    for x, name in texts:  # text-anchor middle at the projected u (points: 0.72 per pixel)
        u = dict((n, u) for n, u, _ in labels)[name.strip()]
        assert abs(float(x) - 0.72 * u) < 0.05


def test_render_command_scene_only_keyframe_labels_and_formats(tmp_path):
    from typer.testing import CliRunner

    from fnlp_bench.cli import app

    scene = tmp_path / "s.json"
    scene.write_text(label_scene().to_json())
    acts = tmp_path / "a.txt"
    acts.write_text("pick r0 b\n")  # b is in reach of r0 (a is not)
    cli = CliRunner()

    def render(*args):
        return cli.invoke(app, ["render", "--scene", str(scene), "--width", "160", "--height", "120", *args])

    r = render("--out", str(tmp_path / "start.png"))
    assert r.exit_code == 0, r.output
    r = render("--out", str(tmp_path / "plain.png"), "--no-labels")
    assert r.exit_code == 0, r.output
    start, plain = (np.asarray(Image.open(tmp_path / n)) for n in ("start.png", "plain.png"))
    assert start.shape == (120, 160, 3) and (start != plain).any()
    with BulletWorld(label_scene()) as w:
        w.render(tmp_path / "api.png", 160, 120)
    assert (tmp_path / "api.png").read_bytes() == (tmp_path / "plain.png").read_bytes()  # the start scene
    for fmt, magic in (("pdf", b"%PDF-"), ("svg", b"<?xml")):
        r = render("--out", str(tmp_path / f"s.{fmt}"), "--format", fmt)
        assert r.exit_code == 0, r.output
        assert (tmp_path / f"s.{fmt}").read_bytes()[:5] == magic
    r = render("--actions", str(acts), "--out", str(tmp_path / "k0.png"), "--keyframe", "0")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "k0.png").read_bytes() == (tmp_path / "start.png").read_bytes()
    for args, fragment in ((("--out", str(tmp_path / "k.png"), "--keyframe", "1"), "needs the action sequence"),
                           (("--out", str(tmp_path / "x.png"), "--format", "pdf"), "does not match --format pdf"),
                           (("--out", str(tmp_path / "x.png"), "--format", "gif"), "unknown image format 'gif'"),
                           (("--out", str(tmp_path / "x.jpg"),), "expected a .png, .pdf or .svg")):
        r = render(*args)  # the CLI's one error handler: exit 2, one 'error: ...' line
        assert r.exit_code == 2 and "error: " in r.output and fragment in r.output, (args, r.output)
    r = render("--out", str(tmp_path / "x.png"), "--width", "100000", "--height", "100000")
    assert r.exit_code == 2 and "render width 100000: expected 1..4096 pixels" in r.output, r.output
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(("k", "x"))) == ["k0.png"]

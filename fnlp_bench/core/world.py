"""PyBullet world built from a :class:`~fnlp_bench.core.scene.Scene` (for checks and pictures).

Each :class:`BulletWorld` owns its own PyBullet client in DIRECT mode (no GUI, no global
client), so several worlds can coexist in one process.  Tables and objects are
``GEOM_BOX`` multibodies (mass 0: nothing is simulated; poses are set kinematically),
robots are the Panda URDF with a fixed base and both finger joints at
:data:`FINGER_OPENING`.  Units: metres, radians; poses are world frame.

Pictures: :meth:`BulletWorld.snapshot` renders with the TinyRenderer and projects the robots'
and objects' label anchors with the same matrices (:func:`camera_matrices`, :func:`project`);
:func:`write_image` saves PNG (labels drawn by Pillow), or PDF / SVG (matplotlib, the pixels as
one embedded image, the labels as vector text).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fnlp_bench import quiet_c_output, quiet_c_stdout

with quiet_c_output():  # PyBullet's C code prints "pybullet build time: ..." on import (stderr)
    import pybullet
import pybullet_data
from pybullet_utils import bullet_client

from fnlp_bench.errors import UserError
from fnlp_bench.core.limits import check_render_size
from fnlp_bench.core.scene import Scene

try:  # the shared robot model; fall back to the same constants while it is unavailable
    from fnlp_bench.core.robot import FINGER_OPENING, GRASP_LINK_INDEX, HOME, PANDA_URDF
except (ImportError, OSError):  # pragma: no cover - only during development
    PANDA_URDF = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")
    HOME = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 2.0, -0.5])
    FINGER_OPENING = 0.04
    GRASP_LINK_INDEX = 11

__all__ = ["BulletWorld", "render_scene", "DEFAULT_CAMERA", "ARM_JOINTS", "FINGER_JOINTS", "IMAGE_FORMATS",
           "LABEL_STYLE", "camera_matrices", "project", "label_font_px", "draw_labels", "axes_labels", "image_format",
           "write_image"]

#: PyBullet joint indices of the 7 arm joints and the two finger joints of the Panda URDF.
ARM_JOINTS: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS: tuple[int, ...] = (9, 10)

#: RGBA colours (similar to the paper's figures).
MAIN_TABLE_RGBA = (0.92, 0.92, 0.92, 1.0)
PAD_RGBA = (0.55, 0.55, 0.58, 1.0)
OBSTACLE_RGBA = (0.55, 0.36, 0.2, 1.0)
BLOCK_PALETTE: tuple[tuple[float, float, float, float], ...] = (
    (0.85, 0.15, 0.15, 1.0),
    (0.15, 0.45, 0.85, 1.0),
    (0.2, 0.7, 0.25, 1.0),
    (0.95, 0.75, 0.1, 1.0),
    (0.6, 0.25, 0.75, 1.0),
    (0.1, 0.75, 0.75, 1.0),
    (0.95, 0.45, 0.1, 1.0),
    (0.9, 0.4, 0.65, 1.0),
)

#: Default camera: orbit around ``target`` (world, metres) at ``distance``; ``yaw`` and
#: ``pitch`` in degrees as in ``pybullet.computeViewMatrixFromYawPitchRoll``; ``fov`` in
#: degrees.  It looks at the table from the front (-y side, behind r0/r1) and above.
DEFAULT_CAMERA: dict[str, Any] = {
    "target": (0.0, 0.1, 0.65),
    "distance": 2.4,
    "yaw": 0.0,
    "pitch": -45.0,
    "fov": 50.0,
    "near": 0.05,
    "far": 10.0,
}


def _quat_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


class BulletWorld:
    """A PyBullet DIRECT-mode world for one scene (use as a context manager).

    ``body_ids`` maps every entity name (tables, robots, objects) to its body id in this
    world's client ``self.client`` (a :class:`pybullet_utils.bullet_client.BulletClient`).
    Robots start at :data:`HOME`, objects at their scene start poses.
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        with quiet_c_stdout():  # PyBullet prints "argv[0]=" on connect; keep stdout clean (JSON output)
            self.client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self._closed = False
        self.body_ids: dict[str, int] = {}
        c = self.client
        try:
            for t in scene.tables:
                rgba = MAIN_TABLE_RGBA if t is scene.tables[0] else PAD_RGBA
                pos = (t.x, t.y, t.top_z - t.size[2] / 2.0)
                self.body_ids[t.name] = self._box(t.size, pos, t.yaw, rgba)
            n_block = 0
            for o in scene.objects:
                if o.kind == "block":
                    rgba = BLOCK_PALETTE[n_block % len(BLOCK_PALETTE)]
                    n_block += 1
                else:
                    rgba = OBSTACLE_RGBA
                x, y, z, yaw = scene.object_start_world(o.name)
                self.body_ids[o.name] = self._box(o.size, (x, y, z), yaw, rgba)
            for r in scene.robots:
                bid = c.loadURDF(
                    PANDA_URDF,
                    basePosition=(r.x, r.y, r.z),
                    baseOrientation=_quat_yaw(r.yaw),
                    useFixedBase=True,
                )
                self.body_ids[r.name] = bid
                for j in FINGER_JOINTS:
                    c.resetJointState(bid, j, FINGER_OPENING)
                self.set_robot(r.name, HOME)
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ construction
    def _box(
        self, size: Sequence[float], pos: Sequence[float], yaw: float, rgba: Sequence[float]
    ) -> int:
        c = self.client
        half = [s / 2.0 for s in size]
        col = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        vis = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba))
        return c.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=list(pos),
            baseOrientation=_quat_yaw(yaw),
        )

    def __enter__(self) -> BulletWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if not self._closed:
            self._closed = True
            try:
                self.client.disconnect()
            except pybullet.error:  # pragma: no cover
                pass

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ state
    def _body(self, name: str) -> int:
        if name not in self.body_ids:
            self.scene.entity(name)  # raises UserError with a suggestion
        return self.body_ids[name]

    def set_robot(self, name: str, q: Sequence[float] | np.ndarray) -> None:
        """Set the 7 arm joint angles (radians) of robot ``name`` (fingers stay open)."""
        self.scene.robot(name)
        qa = np.asarray(q, dtype=float).reshape(-1)
        if qa.shape != (7,) or not np.all(np.isfinite(qa)):
            raise UserError(f"robot {name!r}: expected 7 finite joint angles (got {np.asarray(q).tolist()})")
        bid = self.body_ids[name]
        for j, v in zip(ARM_JOINTS, qa):
            self.client.resetJointState(bid, j, float(v))

    def robot_q(self, name: str) -> np.ndarray:
        """Current 7 arm joint angles (radians) of robot ``name``."""
        self.scene.robot(name)
        bid = self.body_ids[name]
        return np.array([self.client.getJointState(bid, j)[0] for j in ARM_JOINTS])

    def set_object(self, name: str, pose: Sequence[float] | np.ndarray) -> None:
        """Place object ``name`` with its centre at world pose ``(x, y, z, yaw)``."""
        self.scene.object(name)
        p = np.asarray(pose, dtype=float).reshape(-1)
        if p.shape != (4,) or not np.all(np.isfinite(p)):
            raise UserError(f"object {name!r}: expected a pose (x, y, z, yaw) of 4 finite numbers (got {np.asarray(pose).tolist()})")
        self.client.resetBasePositionAndOrientation(
            self.body_ids[name], p[:3].tolist(), _quat_yaw(float(p[3]))
        )

    def object_pose(self, name: str) -> np.ndarray:
        """World pose ``(x, y, z, yaw)`` of object ``name``'s centre (yaw about world z).

        Only meaningful for poses set by :meth:`set_object` (z-axis rotations).
        """
        self.scene.object(name)
        pos, quat = self.client.getBasePositionAndOrientation(self.body_ids[name])
        yaw = self.client.getEulerFromQuaternion(quat)[2]
        return np.array([pos[0], pos[1], pos[2], yaw])

    def set_state(
        self,
        q: Mapping[str, Sequence[float] | np.ndarray] | None = None,
        poses: Mapping[str, Sequence[float] | np.ndarray] | None = None,
    ) -> None:
        """Set the given robots' joint angles and objects' world poses (others unchanged)."""
        for name, qi in (q or {}).items():
            self.set_robot(name, qi)
        for name, pi in (poses or {}).items():
            self.set_object(name, pi)

    def reset(self) -> None:
        """Robots to :data:`HOME`, objects to their start poses."""
        for r in self.scene.robots:
            self.set_robot(r.name, HOME)
        for o in self.scene.objects:
            self.set_object(o.name, self.scene.object_start_world(o.name))

    # ------------------------------------------------------------------ queries
    def grasp_frame(self, robot: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation matrix (3, 3) of the robot's grasp frame.

        The grasp frame is link :data:`GRASP_LINK_INDEX` (``panda_grasptarget``) link frame.
        """
        self.scene.robot(robot)
        st = self.client.getLinkState(self.body_ids[robot], GRASP_LINK_INDEX, computeForwardKinematics=1)
        p = np.array(st[4], dtype=float)
        R = np.array(self.client.getMatrixFromQuaternion(st[5]), dtype=float).reshape(3, 3)
        return p, R

    def closest_distance(self, a: str, b: str, max_distance: float = 1.0) -> float:
        """Minimum signed distance (metres, negative = penetration) between entities ``a`` and ``b``.

        Considers all links of robots (for robot vs robot every link pair).  Returns
        ``max_distance`` when nothing is within ``max_distance``.
        """
        ia, ib = self._body(a), self._body(b)
        if a == b:
            raise UserError(f"closest_distance: {a!r} given twice; pass two different entities")
        self.client.performCollisionDetection()
        pts = self.client.getClosestPoints(ia, ib, distance=float(max_distance))
        if not pts:
            return float(max_distance)
        return float(min(min(pt[8] for pt in pts), max_distance))

    # ------------------------------------------------------------------ pictures
    def label_points(self) -> dict[str, np.ndarray]:
        """World anchor (x, y, z) of each label: a robot's base position, an object's current centre."""
        pts = {r.name: np.array([r.x, r.y, r.z], dtype=float) for r in self.scene.robots}
        for o in self.scene.objects:
            pts[o.name] = self.object_pose(o.name)[:3]
        return pts

    def snapshot(
        self, width: int = 640, height: int = 480, camera: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, list[tuple[str, float, float]]]:
        """Render with the TinyRenderer: the RGB image ``(height, width, 3)`` (uint8) and the
        labels ``(name, u, v)`` of the robots and objects whose anchor (:meth:`label_points`)
        projects into the image (pixels: ``u`` right, ``v`` down, from the top-left corner).

        ``camera`` overrides keys of :data:`DEFAULT_CAMERA` (see :func:`camera_matrices`).  Each side
        is at most :data:`~fnlp_bench.core.limits.MAX_RENDER_SIDE` pixels (else a one-line UserError).
        """
        check_render_size(width, height)  # the TinyRenderer aborts the process beyond a few 10^4 pixels a side
        view, proj = camera_matrices(width, height, camera)
        img = self.client.getCameraImage(
            int(width),
            int(height),
            viewMatrix=view,
            projectionMatrix=proj,
            renderer=pybullet.ER_TINY_RENDERER,
            lightDirection=[0.4, -0.6, 1.0],
            shadow=1,
        )
        rgba = np.reshape(np.asarray(img[2], dtype=np.uint8), (height, width, 4))
        pts = self.label_points()
        uv, front = project(np.array(list(pts.values())).reshape(-1, 3), view, proj, width, height)
        labels = [(name, float(u), float(v)) for name, (u, v), ok in zip(pts, uv, front)
                  if ok and 0.0 <= u < width and 0.0 <= v < height]
        return np.ascontiguousarray(rgba[:, :, :3]), labels

    def render(
        self,
        path: str | Path,
        width: int = 640,
        height: int = 480,
        camera: Mapping[str, Any] | None = None,
        labels: bool = False,
        fmt: str | None = None,
    ) -> None:
        """Render with the TinyRenderer and save to ``path`` (see :func:`write_image`).

        ``camera`` overrides keys of :data:`DEFAULT_CAMERA`; instead of ``target``/``distance``
        /``yaw``/``pitch`` it may give ``eye`` and ``target`` (and optional ``up``, default +z).
        ``labels``: draw the robots' and objects' names at their projected positions.
        ``fmt``: ``png | pdf | svg`` (default: from ``path``'s suffix, else PNG).
        """
        rgb, marks = self.snapshot(width, height, camera)
        write_image(path, rgb, marks if labels else (), fmt)


#: File formats of :func:`write_image` (and of the report's figures).
IMAGE_FORMATS: tuple[str, ...] = ("png", "pdf", "svg")

#: Look of a label: black text on a white box with a thin black edge.
LABEL_STYLE: dict[str, Any] = {"text": (0, 0, 0), "box": (255, 255, 255), "edge": (0, 0, 0), "pad": 2}


def camera_matrices(
    width: int, height: int, camera: Mapping[str, Any] | None = None
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """PyBullet's view and projection matrices (16 floats each, column-major, OpenGL
    conventions) for an image of ``width`` x ``height`` pixels, as :meth:`BulletWorld.snapshot`
    passes them to the TinyRenderer.  ``camera`` overrides keys of :data:`DEFAULT_CAMERA`;
    instead of ``target``/``distance``/``yaw``/``pitch`` it may give ``eye`` and ``target``
    (and optional ``up``, default +z)."""
    cam = dict(DEFAULT_CAMERA)
    if camera:
        unknown = set(camera) - set(DEFAULT_CAMERA) - {"eye", "up", "roll"}
        if unknown:
            raise UserError(
                f"render: unknown camera key(s) {sorted(unknown)}; use eye/target/up or "
                "target/distance/yaw/pitch/fov/near/far"
            )
        cam.update(camera)
    if "eye" in cam:
        view = pybullet.computeViewMatrix(
            cameraEyePosition=list(cam["eye"]),
            cameraTargetPosition=list(cam["target"]),
            cameraUpVector=list(cam.get("up", (0.0, 0.0, 1.0))),
        )
    else:
        view = pybullet.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=list(cam["target"]),
            distance=float(cam["distance"]),
            yaw=float(cam["yaw"]),
            pitch=float(cam["pitch"]),
            roll=float(cam.get("roll", 0.0)),
            upAxisIndex=2,
        )
    proj = pybullet.computeProjectionMatrixFOV(
        fov=float(cam["fov"]), aspect=width / height, nearVal=float(cam["near"]), farVal=float(cam["far"])
    )
    return tuple(view), tuple(proj)


def project(
    points: np.ndarray, view: Sequence[float], proj: Sequence[float], width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel positions ``(N, 2)`` of world points ``(N, 3)`` (``u`` right, ``v`` down, from the
    image's top-left corner; pixel ``(i, j)`` covers ``[i, i+1) x [j, j+1)``) under PyBullet's
    column-major ``view`` / ``proj`` matrices, and whether each point is in front of the camera."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    M = np.asarray(proj, dtype=float).reshape(4, 4).T @ np.asarray(view, dtype=float).reshape(4, 4).T
    clip = np.c_[P, np.ones(len(P))] @ M.T
    w = clip[:, 3]
    front = w > 1e-9
    ndc = clip[:, :2] / np.where(front, w, 1.0)[:, None]
    uv = np.c_[(ndc[:, 0] + 1.0) * 0.5 * width, (1.0 - ndc[:, 1]) * 0.5 * height]
    return uv, front


def label_font_px(height: int) -> int:
    """Label text height (pixels) for an image ``height`` pixels tall."""
    return max(9, int(round(height / 32)))


def draw_labels(rgb: np.ndarray, labels: Sequence[tuple[str, float, float]], font_px: int | None = None) -> np.ndarray:
    """A copy of image ``rgb`` with each label's name drawn (Pillow) on a small box centred on
    its pixel position ``(u, v)``."""
    from PIL import Image, ImageDraw, ImageFont  # lazy: only pictures need Pillow

    img = Image.fromarray(np.asarray(rgb, dtype=np.uint8), "RGB")
    draw = ImageDraw.Draw(img)
    font = ImageFont.load_default(size=font_px or label_font_px(img.height))
    pad = LABEL_STYLE["pad"]
    for name, u, v in labels:
        x0, y0, x1, y1 = draw.textbbox((u, v), name, font=font, anchor="mm")
        draw.rectangle((x0 - pad, y0 - pad, x1 + pad, y1 + pad), fill=LABEL_STYLE["box"],
                       outline=LABEL_STYLE["edge"])
        draw.text((u, v), name, fill=LABEL_STYLE["text"], font=font, anchor="mm")
    return np.asarray(img)


def axes_labels(ax: Any, labels: Sequence[tuple[str, float, float]], fontsize: float = 7.0) -> None:
    """Draw labels as (vector) text on a matplotlib Axes that shows the render with
    ``imshow`` (data coordinates = pixel indices, so pixel position ``u`` is at ``u - 0.5``)."""
    box = [c / 255 for c in LABEL_STYLE["box"]]
    edge = [c / 255 for c in LABEL_STYLE["edge"]]
    for name, u, v in labels:
        ax.text(u - 0.5, v - 0.5, name, ha="center", va="center", fontsize=fontsize,
                color=[c / 255 for c in LABEL_STYLE["text"]],
                bbox={"boxstyle": "square,pad=0.15", "facecolor": box, "edgecolor": edge, "linewidth": 0.5})


def image_format(path: str | Path, fmt: str | None = None) -> str:
    """``fmt`` (checked against :data:`IMAGE_FORMATS`), else ``path``'s suffix if it is one of
    them, else ``png``."""
    if fmt is None:
        suffix = Path(path).suffix.lower().lstrip(".")
        return suffix if suffix in IMAGE_FORMATS else "png"
    f = str(fmt).lower()
    if f not in IMAGE_FORMATS:
        raise UserError(f"unknown image format {fmt!r}; use one of {', '.join(IMAGE_FORMATS)}")
    return f


def write_image(
    path: str | Path, rgb: np.ndarray, labels: Sequence[tuple[str, float, float]] = (), fmt: str | None = None
) -> Path:
    """Save a render (parents created).  ``png``: the pixels, labels drawn in by Pillow
    (:func:`draw_labels`).  ``pdf`` / ``svg`` (matplotlib): the pixels embedded as one image at
    their own resolution (1 pixel = 1/100 inch) and the labels as vector text on top (PDF:
    TrueType text; SVG: ``<text>`` elements, the font not embedded, and the image as a base64
    PNG).  ``fmt`` as in :func:`image_format`."""
    f = image_format(path, fmt)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    rgb = np.asarray(rgb, dtype=np.uint8)
    if f == "png":
        from PIL import Image  # lazy: only pictures need Pillow

        Image.fromarray(draw_labels(rgb, labels) if labels else rgb, "RGB").save(str(p), format="PNG")
        return p
    import matplotlib  # lazy: slow to import, only vector pictures need it
    from matplotlib.figure import Figure  # lazy: matplotlib

    h, w = rgb.shape[:2]
    with matplotlib.rc_context({"svg.fonttype": "none", "pdf.fonttype": 42, "svg.hashsalt": "fnlp-bench"}):
        fig = Figure(figsize=(w / 100, h / 100), dpi=100)
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.imshow(rgb, interpolation="none")
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_axis_off()
        axes_labels(ax, labels, fontsize=label_font_px(h) * 0.72)  # pixels at 100 dpi -> points
        meta = {"CreationDate": None} if f == "pdf" else {"Date": None}  # no time stamp: same input, same bytes
        fig.savefig(str(p), format=f, dpi=100, metadata=meta)
    return p


def render_scene(
    scene: Scene,
    path: str | Path,
    q: Mapping[str, Sequence[float] | np.ndarray] | None = None,
    poses: Mapping[str, Sequence[float] | np.ndarray] | None = None,
    **kw: Any,
) -> None:
    """Render ``scene`` to an image: robots at :data:`HOME` and objects at their start poses,
    overridden by ``q`` (robot -> 7 joint angles) and ``poses`` (object -> (x, y, z, yaw));
    ``kw`` goes to :meth:`BulletWorld.render` (``width``, ``height``, ``camera``, ``labels``, ``fmt``)."""
    with BulletWorld(scene) as w:
        w.set_state(q, poses)
        w.render(path, **kw)

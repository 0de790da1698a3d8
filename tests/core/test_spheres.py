"""Tests for the packaged Panda collision spheres (fnlp_bench/core/panda_spheres.json): densely
sampled collision-mesh and convex-hull surface points lie inside the spheres of their link, and a
PyBullet hand/finger-box contact is always a sphere-model contact."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial import ConvexHull

from fnlp_bench.core import robot as R

PYBULLET_MARGIN = 0.001  # PyBullet's convex-hull collision margin: the spheres must cover it too
HAND_LINKS = (8, 9, 10)


def _link_meshes() -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """PyBullet link index -> (vertices (V, 3), triangles (T, 3)) of its collision mesh, link frame."""
    root = ET.parse(R.PANDA_URDF).getroot()
    name_to_index = {"panda_link0": -1}
    name_to_index.update({R._JOINTS[n].child: i for i, n in enumerate(R.JOINT_NAMES)})
    out = {}
    for link in root.findall("link"):
        for col in link.findall("collision"):
            fn = col.find("geometry/mesh").get("filename").replace("package://", "")
            verts, faces = [], []
            with open(os.path.join(os.path.dirname(R.PANDA_URDF), fn)) as fh:
                for ln in fh:
                    if ln.startswith("v "):
                        verts.append([float(t) for t in ln.split()[1:4]])
                    elif ln.startswith("f "):
                        idx = [int(t.split("/")[0]) for t in ln.split()[1:]]
                        faces += [(idx[0], idx[i], idx[i + 1]) for i in range(1, len(idx) - 1)]
            v = np.array(verts)
            f = np.array(faces) - 1  # obj indices are 1-based
            org = col.find("origin")
            if org is not None:
                rpy = [float(t) for t in org.get("rpy", "0 0 0").split()]
                xyz = [float(t) for t in org.get("xyz", "0 0 0").split()]
                v = v @ R.rpy_matrix(*rpy).T + np.array(xyz)
            out[name_to_index[link.get("name")]] = (v, f)
    return out


def _sample_triangles(v: np.ndarray, f: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points uniformly on the triangle soup (v, f), plus all vertices and edge midpoints."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    t = rng.choice(len(f), size=n, p=area / area.sum())
    u, w = rng.random(n), rng.random(n)
    flip = u + w > 1
    u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
    pts = a[t] + u[:, None] * (b[t] - a[t]) + w[:, None] * (c[t] - a[t])
    return np.concatenate([pts, v, 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)])


def _depth(points: np.ndarray, link: int) -> np.ndarray:
    """(N,) max over the link's spheres of (radius - distance to centre): > 0 inside the union."""
    m = R.PANDA_SPHERES
    sel = m.link_index == link
    d = np.linalg.norm(points[:, None, :] - m.local_center[sel][None], axis=2)
    return (m.radius[sel][None] - d).max(axis=1)


@pytest.mark.parametrize("link", [-1, 0, 1, 2, 3, 4, 5, 6, 8, 9, 10])
def test_mesh_and_hull_surface_inside_spheres(link: int) -> None:
    """Mesh surface and convex-hull surface (what PyBullet collides with) lie >= 1 mm inside the union."""
    rng = np.random.default_rng(10 + link)
    v, f = _link_meshes()[link]
    hull = ConvexHull(v)
    for name, pts in (
        ("mesh", _sample_triangles(v, f, 20000, rng)),
        ("hull", _sample_triangles(v, hull.simplices, 20000, rng)),
    ):
        depth = _depth(pts, link)
        assert depth.min() >= PYBULLET_MARGIN, f"link {link} {name}: min depth {depth.min() * 1000:.2f} mm"


def _box_signed_distance(points: np.ndarray, rot: np.ndarray, pos: np.ndarray, half: np.ndarray) -> np.ndarray:
    local = (points - pos) @ rot
    d = np.abs(local) - half
    return np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(axis=-1), 0.0)


def test_pybullet_hand_box_contact_implies_sphere_contact(panda_at_random_base) -> None:
    """200 boxes near the hand/fingers: a PyBullet contact with the link is a contact with its spheres,
    and when separated the sphere distance is <= PyBullet's; enough contacts and near misses occur."""
    rng = np.random.default_rng(7)
    with panda_at_random_base(rng) as (cid, rid, base):
        n, n_contact, n_close = 200, 0, 0
        qs = rng.uniform(R.JOINT_LOWER, R.JOINT_UPPER, size=(n, 7))
        centers, _ = R.sphere_centers(qs, base, with_jacobian=False)
        m = R.PANDA_SPHERES
        for b in range(n):
            for j in range(7):
                pb.resetJointState(rid, j, float(qs[b, j]), physicsClientId=cid)
            for j in (9, 10):
                pb.resetJointState(rid, j, R.FINGER_OPENING, physicsClientId=cid)
            link = HAND_LINKS[b % 3]
            ls = m.link_index == link
            # a random box about touching a random sphere of the link
            k = rng.choice(np.flatnonzero(ls))
            half = rng.uniform(0.005, 0.05, 3)
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            pos = centers[b, k] + direction * (m.radius[k] + half.max() + rng.uniform(-0.03, 0.02))
            quat = pb.getQuaternionFromEuler(rng.uniform(-np.pi, np.pi, 3).tolist())
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=cid)
            box = pb.createMultiBody(0.0, shape, basePosition=pos.tolist(), baseOrientation=quat, physicsClientId=cid)
            pts = pb.getClosestPoints(rid, box, distance=10.0, linkIndexA=link, physicsClientId=cid)
            pb.removeBody(box, physicsClientId=cid)
            d_pb = min(p[8] for p in pts)
            rot = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
            d_sph = float((_box_signed_distance(centers[b, ls], rot, pos, half) - m.radius[ls]).min())
            n_contact += d_pb < 0
            n_close += 0 <= d_pb < 0.01
            if d_pb < 0:  # PyBullet contact (d_pb is then a penetration depth): a sphere contact too
                assert d_sph <= 0.0, (b, link, d_pb, d_sph)
            else:
                assert d_sph <= d_pb + 1e-4, (b, link, d_pb, d_sph)
    print(f"hand/finger boxes: {n_contact} PyBullet contacts, {n_close} separated by < 1 cm, of {n}")
    assert n_contact >= 30 and n_close >= 10, (n_contact, n_close)

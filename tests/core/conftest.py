"""Shared fixtures of the fnlp_bench.core tests."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pybullet as pb
import pytest

from fnlp_bench.core import robot as R


@contextmanager
def _panda_at_random_base(rng: np.random.Generator):
    """A DIRECT PyBullet client with the Panda at a base pose drawn from ``rng`` (x, y, z in [-1, 1],
    a yaw); yields ``(client, robot, base 4x4)`` and disconnects afterwards."""
    x, y, z = rng.uniform(-1.0, 1.0, 3)
    yaw = float(rng.uniform(-np.pi, np.pi))
    base = R.base_transform(float(x), float(y), float(z), yaw)
    cid = pb.connect(pb.DIRECT)
    try:
        rid = pb.loadURDF(R.PANDA_URDF, [float(x), float(y), float(z)], pb.getQuaternionFromEuler([0.0, 0.0, yaw]),
                          useFixedBase=True, physicsClientId=cid)
        yield cid, rid, base
    finally:
        pb.disconnect(cid)


@pytest.fixture(scope="session")
def panda_at_random_base():
    """``panda_at_random_base(rng)``: a context manager, see :func:`_panda_at_random_base`."""
    return _panda_at_random_base

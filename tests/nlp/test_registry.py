"""The constraint-type registry (fnlp_bench.nlp.constraints): what the builder emits is registered,
and the type-indexed layouts that stored data and trained models depend on are unchanged."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from fnlp_bench.core.sampling import instance
from fnlp_bench.nlp import CONSTRAINT_TYPES, EDGE_ARITY, EDGE_SUBTYPES, TYPES, build_nlp
from fnlp_bench.nlp.constraints.base import ConstraintType, register


def test_the_type_indexed_layouts_are_the_released_ones():
    # the stored schema's type codes, the HDF5 edge groups and the GNN's message networks follow these
    assert CONSTRAINT_TYPES == ("Ref", "Grasp", "Pos", "Equal", "Kin", "PoseDiff", "Collision")
    assert list(EDGE_ARITY.items()) == [("Equal", 2), ("Kin", 4), ("PoseDiff", 3), ("Collision", 2)]
    assert EDGE_SUBTYPES == {"Equal": ("",), "Kin": ("handover", "pick", "place"),
                             "PoseDiff": ("gripper", "object", "table"),
                             "Collision": ("object-object", "robot-object", "robot-robot")}


def test_each_type_lives_in_its_own_module():
    modules = [t.module for t in TYPES.values()]
    assert len(set(modules)) == len(modules)
    for t in TYPES.values():
        assert getattr(importlib.import_module(t.module), t.name.upper()) is t


def test_a_type_cannot_be_registered_twice():
    with pytest.raises(ValueError, match="registered twice"):
        register(ConstraintType("Kin", __name__, lambda c, a: None))


@pytest.mark.parametrize("seed", range(6))
def test_built_constraints_are_registered_and_within_their_arity(seed):
    nlp = build_nlp(*instance(np.random.default_rng(seed)))
    for c in nlp.constraints:
        t = TYPES[c.type]
        assert len(c.variables) <= t.arity
        assert t.box == (c.bounds() is not None)
        if len(c.variables) > 1:  # a hyperedge of the stored graph: its subtype has a message network
            assert c.subtype in t.edge_subtypes, c.name
        if c.type == "Collision":  # every collision row is compared with PyBullet's meshes
            assert t.pybullet[c.subtype] == "distance"


def test_grasp_subtypes_are_appended_and_unary():
    """One ``Grasp`` subtype per grasp mode, ``top`` keeping the released empty subtype; ``Grasp`` is
    unary, so it adds no message network (old checkpoints keep their edge types)."""
    assert TYPES["Grasp"].edge_subtypes == ("", "flip", "side", "side-flip")
    assert "Grasp" not in EDGE_SUBTYPES

"""The spec embedding: fixed length, deterministic, distinguishes robots, order-one features."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jepa_shield.embodiment.embedding import EMBEDDING_DIM, SCALES, embed
from jepa_shield.embodiment.spec import builtin_names, load_embodiment


@pytest.fixture(scope="module")
def vectors():
    return {n: embed(load_embodiment(n)) for n in builtin_names()}


def test_fixed_length_and_dtype(vectors) -> None:
    for v in vectors.values():
        assert v.shape == (EMBEDDING_DIM,) and v.dtype == np.float32
        assert np.isfinite(v).all()


def test_order_one_features(vectors) -> None:
    """The documented scales keep every built-in's features within a few units."""
    for name, v in vectors.items():
        assert np.abs(v).max() < 5.0, name
    assert all(s > 0 for s in SCALES.values())


def test_identical_specs_identical_vectors(vectors) -> None:
    for name, v in vectors.items():
        again = embed(load_embodiment(name))
        assert np.array_equal(v, again)
        assert embed(load_embodiment(name).with_overrides()).tobytes() == v.tobytes()


# The same arm simulated twice: LIBERO's Panda is robosuite's (one chain, ranges and limits from
# the same MJCF); the specs differ in the gripper's sphere cover, which the embedding does not read.
SAME_ARM = {frozenset({"libero_panda", "robosuite_panda"})}


def test_different_robots_different_vectors(vectors) -> None:
    for a, b in itertools.combinations(vectors, 2):
        if frozenset({a, b}) in SAME_ARM:
            continue
        assert np.linalg.norm(vectors[a] - vectors[b]) > 0.5, (a, b)


def test_infinite_workspace_is_flagged() -> None:
    emb = load_embodiment("diffdrive")  # no workspace box: infinite bounds
    v = embed(emb)
    assert np.isfinite(v).all() and v[-1] == 0.0
    assert embed(load_embodiment("panda"))[-1] == 1.0


@settings(max_examples=30, deadline=None)
@given(
    field=st.sampled_from(["brake_decel_mps2", "reaction_time_s", "base_lin_vel", "ee_lin_vel"]),
    factor=st.floats(1.1, 3.0),
)
def test_changing_a_limit_changes_the_vector(field: str, factor: float) -> None:
    emb = load_embodiment("mobile_manipulator")
    limits = emb.limits.model_dump()
    limits[field] *= factor
    other = emb.with_overrides(limits=limits)
    assert not np.array_equal(embed(emb), embed(other))

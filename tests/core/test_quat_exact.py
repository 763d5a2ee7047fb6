"""The per-frame primitives written for speed give the textbook formulas' numbers to the last bit.

``core/quat.py`` computes products as whole-array operations on gathered components, the turning
filter takes a percentile in Python, forward kinematics keeps rest-relative matrices per rig: each is
checked here against the plain formula, component by component, in the same order of operations, over
random values from 1e-8 to 1e8 and several broadcasting shapes (docs/ARCHITECTURE.md, what a frame costs).
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from kinect_retarget.core.quat import (cross3, length, length3, matrix_from_quat, quat_from_axis_angle,
                                       quat_multiply, vector_norm)
from kinect_retarget.core.rig import RestData
from kinect_retarget.core.turning import percentile_linear

SHAPES = [((4,), (4,)), ((7, 4), (7, 4)), ((1, 6, 4), (6, 4)), ((5, 1, 4), (1, 3, 4)), ((2, 9, 4), (2, 9, 4))]


def _values(rng, shape, scale):
    v = rng.normal(size=shape) * scale
    v.flat[::7] = 0.0
    v.flat[3::11] = -0.0
    return v


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal to the bit (NaN where NaN, the sign of zero too), C-ordered alike."""
    return (a.shape == b.shape and a.flags.c_contiguous == b.flags.c_contiguous
            and np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b)))


@pytest.mark.parametrize("scale", [1e-8, 1.0, 1e8])
@pytest.mark.parametrize("shapes", SHAPES)
def test_quaternion_and_cross_products_are_the_component_formulas(shapes, scale):
    rng = np.random.default_rng(7)
    a, b = _values(rng, shapes[0], scale), _values(rng, shapes[1], 1.0)
    aw, ax, ay, az = (a[..., k] for k in range(4))
    bw, bx, by, bz = (b[..., k] for k in range(4))
    product = np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)
    assert _same(quat_multiply(a, b), product)
    u, v = a[..., 1:], b[..., 1:]  # views with a stride, as callers pass them
    cross = np.stack([u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1], u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
                      u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]], axis=-1)
    assert _same(cross3(u, v), cross)
    assert _same(vector_norm(u), np.linalg.norm(u, axis=-1))


@pytest.mark.parametrize("shape", [(4,), (11, 4), (3, 5, 4)])
def test_rotation_matrices_and_axis_angles_are_the_component_formulas(shape):
    rng = np.random.default_rng(3)
    q = rng.normal(size=shape)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = (q[..., k] for k in range(4))
    m = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                  np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                  np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], axis=-2)
    assert _same(matrix_from_quat(q), m)
    axis, angle = q[..., 1:], 3.0 * q[..., 0]
    half = 0.5 * angle[..., None]
    assert _same(quat_from_axis_angle(axis, angle), np.concatenate([np.cos(half), axis * np.sin(half)], axis=-1))
    for v in axis.reshape(-1, 3):
        assert length(v.copy()) == float(np.linalg.norm(v))


def test_the_turning_filters_percentile_is_numpys():
    rng = np.random.default_rng(5)
    for n in range(1, 95):
        values = list(rng.normal(0.3, 0.05, size=n) if n % 3 else np.round(rng.normal(0.3, 0.05, size=n), 2))
        for q in (0.0, 10.0, 33.3, 50.0, 90.0, 100.0):
            assert percentile_linear(values, q) == float(np.percentile(values, q)), (n, q)


def test_rest_relative_matrices_follow_a_new_rest_array():
    rng = np.random.default_rng(2)
    mats = np.tile(np.eye(4), (3, 1, 1))
    mats[:, :3, 3] = rng.normal(size=(3, 3))
    rest = RestData(["a", "b", "c"], [-1, 0, 1], mats, rng.normal(size=(3, 3)))
    first = rest.parent_relative()
    np.testing.assert_array_equal(first[2], np.linalg.inv(mats[1]) @ mats[2])
    assert rest.parent_relative() is first  # once per rest array
    moved = mats.copy()
    moved[1, :3, 3] += 1.0
    rest.rest_matrices = moved
    np.testing.assert_array_equal(rest.parent_relative()[2], np.linalg.inv(moved[1]) @ moved[2])


def test_a_subset_and_a_deep_copy_of_rest_data_keep_its_inverses(monkeypatch):
    rng = np.random.default_rng(3)
    mats = np.tile(np.eye(4), (4, 1, 1))
    mats[:, :3, :3] = np.linalg.qr(rng.normal(size=(4, 3, 3)))[0]
    mats[:, :3, 3] = rng.normal(size=(4, 3))
    obj = np.eye(4)
    obj[:3, :3] *= 0.01
    rest = RestData(["a", "b", "c", "d"], [-1, 0, 1, 0], mats, rng.normal(size=(4, 3)), obj)
    sub = rest.subset([0, 1, 2])  # each bone's inverse as the whole rig's, to the bit
    fresh = RestData(["a", "b", "c"], [-1, 0, 1], mats[:3].copy(), rest.tails[:3].copy(), obj)
    np.testing.assert_array_equal(sub.parent_relative(), fresh.parent_relative())
    with pytest.raises(ValueError, match="parent"):
        rest.subset([1, 2])
    np.testing.assert_array_equal(rest.inverse_object_matrix(), np.linalg.inv(obj))
    copied = copy.deepcopy(rest)  # what a batch worker hands each take of a rig bound once

    def no_inverse(*_a, **_k):
        raise AssertionError("inverted again")

    monkeypatch.setattr(np.linalg, "inv", no_inverse)
    np.testing.assert_array_equal(copied.parent_relative(), rest.parent_relative())
    np.testing.assert_array_equal(copied.inverse_object_matrix(), rest.inverse_object_matrix())


def test_the_per_frame_python_floats_give_numpys_bits():
    # What the per-frame code on Python floats relies on (core.ik, core.plausibility, core.turning, core.chest_yaw):
    # a 3-vector's np.dot adds its squares in order, math's atan2 and degrees are numpy's. (math.hypot is not
    # np.hypot, so each place keeps the one it had.)
    rng = np.random.default_rng(5)
    v = rng.normal(size=(20000, 3)) * 10.0 ** rng.uniform(-4, 2, size=(20000, 1))
    for row, (x, y, z) in zip(v, v.tolist()):
        assert float(np.dot(row, row)) ** 0.5 == ((x * x + y * y) + z * z) ** 0.5
        assert length(row) == math.sqrt((x * x + y * y) + z * z) == length3(x, y, z)
        assert float(np.dot(row[:2], row[:2])) ** 0.5 == (x * x + y * y) ** 0.5
    yaw = np.degrees(np.arctan2(v[:, 1], v[:, 0]))
    assert yaw.tolist() == [math.degrees(math.atan2(y, x)) for x, y, _ in v.tolist()]

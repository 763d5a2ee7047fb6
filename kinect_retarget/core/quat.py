"""Quaternion maths, numpy only: w-x-y-z arrays ``(..., 4)``, broadcasting over leading axes.

The one quaternion module of the package (docs/DESIGN.md#quaternions):
Hamilton product, rotation of vectors, minimal arcs, matrix conversions, the
left/right product matrices used by the IK solver, and hemisphere continuity
(q and −q are the same rotation; keys and filters want neighbours in time on
the same side).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError

# ``a ⊗ b`` component k is ((a[A0]·b[B0] + S1·a[A1]·b[B1]) + S2·a[A2]·b[B2]) + S3·a[A3]·b[B3]: the
# textbook formula term by term (a sign flip and x − y = x + (−y) are exact), in four gathers and a few
# whole-array operations instead of some forty on single components (this dominates small batches).
_MUL_A = np.array([0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3])
_MUL_B = np.array([0, 1, 2, 3, 1, 0, 3, 2, 2, 3, 0, 1, 3, 2, 1, 0])
_MUL_SIGN = np.array([1.0, 1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, 1.0, -1.0, -1.0, -1.0, 1.0, 1.0])
# ``a × b`` component k is a[i]·b[j] − a[j]·b[i] for (i, j) = (1, 2), (2, 0), (0, 1): both products gathered at once.
_CROSS_A = np.array([1, 2, 0, 2, 0, 1])
_CROSS_B = np.array([2, 0, 1, 1, 2, 0])


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` (apply ``b`` first), broadcasting over ``(..., 4)``.

    Component by component ``w = aw·bw − ax·bx − ay·by − az·bz``, ``x = aw·bx + ax·bw + ay·bz − az·by``,
    ``y = aw·by − ax·bz + ay·bw + az·bx``, ``z = aw·bz + ax·by − ay·bx + az·bw``, summed left to right."""
    t = a.take(_MUL_A, axis=-1) * _MUL_SIGN * b.take(_MUL_B, axis=-1)
    out = np.add(t[..., 0:4], t[..., 4:8], out=np.empty(t.shape[:-1] + (4,)))  # C order, as callers expect
    out += t[..., 8:12]
    out += t[..., 12:16]
    return out


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` for ``(..., 3)`` without its axis shuffling (it dominates small batches)."""
    t = a.take(_CROSS_A, axis=-1) * b.take(_CROSS_B, axis=-1)
    return np.subtract(t[..., :3], t[..., 3:], out=np.empty(t.shape[:-1] + (3,)))  # C order, as callers expect


def length(v: np.ndarray) -> float:
    """``float(np.linalg.norm(v))`` of a contiguous real 1-D ``v``, the same dot product and root without its
    checks (per frame, on one vector)."""
    return math.sqrt(float(v.dot(v)))


def length3(x: float, y: float, z: float) -> float:
    """``length`` of the vector ``(x, y, z)`` given as Python floats: its dot product adds ``(x·x + y·y) + z·z``,
    so the bits are the same."""
    return math.sqrt((x * x + y * y) + z * z)


def vector_norm(v: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """``np.linalg.norm(v, axis=-1)`` of real ``v (..., n)``, the same sum and root without its checks."""
    return np.sqrt(np.add.reduce(v * v, axis=-1, keepdims=keepdims))


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``."""
    w = q[..., :1]
    u = q[..., 1:]
    uv = cross3(u, v)
    return v + 2.0 * (w * uv + cross3(u, uv))


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Unit ``axis (..., 3)`` and ``angle (...)`` radians to ``(..., 4)``."""
    half = 0.5 * np.asarray(angle)
    shape = np.shape(axis)
    if shape[:-1] != half.shape:
        shape = np.broadcast_shapes(shape, half.shape + (3,))
    out = np.empty(shape[:-1] + (4,))
    out[..., 0] = np.cos(half)
    np.multiply(axis, np.sin(half)[..., None], out=out[..., 1:])
    return out


def unit_and_norm(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(v / |v|, |v|)``; a zero vector stays zero (NaN stays NaN)."""
    n = vector_norm(v, keepdims=True)
    return v / np.where(n > 0, n, 1.0), n[..., 0]


def any_perpendicular(v: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to unit ``v (..., 3)``, taken against the axis ``v`` is least along."""
    pick = np.argmin(np.abs(v), axis=-1)
    e = np.eye(3)[pick]
    p, _ = unit_and_norm(cross3(v, e))
    return p


def quat_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The minimal rotation taking unit ``a`` onto unit ``b`` (both ``(..., 3)``), as ``(..., 4)``.

    Axis ``c = a×b/|a×b|``, angle ``θ = atan2(|a×b|, a·b)`` (exact near 0 and π,
    where ``arccos`` loses digits). Parallel vectors give the identity;
    antiparallel ones a half turn about an axis perpendicular to ``a``.
    """
    if np.shape(a) != np.shape(b):
        a, b = np.broadcast_arrays(a, b)
    cross = cross3(a, b)
    s = vector_norm(cross)
    c = np.add.reduce(a * b, axis=-1)
    theta = np.arctan2(s, c)
    axis = cross / np.where(s > 0, s, 1.0)[..., None]
    degenerate = s < 1e-9
    if degenerate.any():
        axis = np.where(degenerate[..., None], any_perpendicular(a), axis)
    return quat_from_axis_angle(axis, theta)


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` to unit quaternions ``(..., 4)`` with w ≥ 0."""
    m = np.asarray(m, dtype=np.float64)
    t = np.trace(m, axis1=-2, axis2=-1)
    cands = np.stack([
        np.stack([1 + t, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                  m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0],
                  1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 1, 2] + m[..., 2, 1]], -1),
        np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1],
                  1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1),
    ], axis=-2)  # (..., 4, 4): row k is 4·q·q_k, best conditioned where |q_k| is largest
    diag = np.stack([1 + t, 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                     1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                     1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1)
    k = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    q, _ = unit_and_norm(q)
    return np.where(q[..., :1] < 0, -q, q)


# Rotation matrix entries row by row: 1 − 2·(yy + zz), 2·(xy − wz), 2·(xz + wy) / 2·(xy + wz), 1 − 2·(xx + zz),
# 2·(yz − wx) / 2·(xz − wy), 2·(yz + wx), 1 − 2·(xx + yy): the two products of each sum (components w x y z =
# 0 1 2 3), the sign of the second, and which entries are on the diagonal.
_MAT_A = (np.array([2, 1, 1, 1, 1, 2, 1, 2, 1]), np.array([2, 2, 3, 2, 1, 3, 3, 3, 1]))
_MAT_B = (np.array([3, 0, 0, 0, 3, 0, 0, 0, 2]), np.array([3, 3, 2, 3, 3, 1, 2, 1, 2]))
_MAT_SIGN = np.array([1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0])
_MAT_DIAGONAL = np.array([True, False, False, False, True, False, False, False, True])


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` to rotation matrices ``(..., 3, 3)``: row by row
    ``1 − 2(y² + z²), 2(xy − wz), 2(xz + wy)``; ``2(xy + wz), 1 − 2(x² + z²), 2(yz − wx)``;
    ``2(xz − wy), 2(yz + wx), 1 − 2(x² + y²)`` (a sign flip and x − y = x + (−y) are exact)."""
    q = np.asarray(q)
    first = q.take(_MAT_A[0], axis=-1) * q.take(_MAT_A[1], axis=-1)
    second = q.take(_MAT_B[0], axis=-1) * q.take(_MAT_B[1], axis=-1)
    twice = 2 * (first + second * _MAT_SIGN)
    return np.where(_MAT_DIAGONAL, 1 - twice, twice).reshape(q.shape[:-1] + (3, 3))


def left_matrix(q: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` matrix ``L`` with ``L(q) @ p == q ⊗ p``."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, -z, y], -1),
                     np.stack([y, z, w, -x], -1), np.stack([z, -y, x, w], -1)], -2)


def right_matrix(q: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` matrix ``R`` with ``R(q) @ p == p ⊗ q``."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, z, -y], -1),
                     np.stack([y, -z, w, x], -1), np.stack([z, y, -x, w], -1)], -2)


def hemisphere_continuous(q: np.ndarray, previous: np.ndarray | None = None, *, axis: int = -3) -> np.ndarray:
    """Flip signs so consecutive quaternions along ``axis`` (time) never jump between q and −q.

    ``q (..., F, M, 4)`` with time at ``axis``; ``previous (..., M, 4)`` the
    frame before the first one (live use), or None.
    """
    at = axis % q.ndim
    q = (np.moveaxis(q, at, 0) if at else q).copy()
    if previous is not None:
        q[0] *= np.where((q[0] * previous).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    if len(q) > 1:
        flips = np.where((q[1:] * q[:-1]).sum(-1, keepdims=True) < 0, -1.0, 1.0)
        q[1:] *= np.cumprod(flips, axis=0)
    return np.moveaxis(q, 0, at) if at else q


def rotate_about_z(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` about world +Z by ``angle`` radians (broadcast against ``v[..., 0]``)."""
    c = np.cos(angle)
    s = np.sin(angle)
    x, y = v[..., 0], v[..., 1]
    return np.stack([c * x - s * y, s * x + c * y, v[..., 2]], axis=-1)


def blend_quaternions(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Normalised lerp of ``q (F, B, 4)`` between samples, shortest arc, then sign-continuous in time: ``(K, B, 4)``."""
    a, b = q[lo], q[hi]
    sign = np.where((a * b).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    out = a * (1 - alpha)[:, None, None] + b * sign * alpha[:, None, None]
    out /= np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-12)
    return hemisphere_continuous(out, axis=0)



def continuous_quaternions(q) -> np.ndarray:
    """Quaternions ``(..., F, 4)`` w-x-y-z with signs chosen so consecutive frames never jump q → −q.

    Each frame keeps the hemisphere of the previous one (non-negative dot
    product); frames that are NaN or all zeros (Kinect's leaf joints) are left
    as they are and do not break the chain.
    """
    q = np.array(q, dtype=np.float64, copy=True)
    if q.ndim < 2 or q.shape[-1] != 4:
        raise ConfigError(f"continuous_quaternions: expected (..., F, 4), got {q.shape}")
    flat = q.reshape(-1, q.shape[-2], 4)
    for chain in flat:
        ref = None
        for i in range(len(chain)):
            v = chain[i]
            if not np.isfinite(v).all() or not v.any():
                continue
            if ref is not None and float(np.dot(ref, v)) < 0.0:
                chain[i] = -v
            ref = chain[i]
    return flat.reshape(q.shape)

__all__ = ["cross3", "length", "vector_norm", "unit_and_norm", "quat_multiply", "quat_conjugate", "quat_rotate", "quat_from_axis_angle", "any_perpendicular", "quat_between", "quat_from_matrix", "matrix_from_quat", "left_matrix", "right_matrix", "hemisphere_continuous", "rotate_about_z", "blend_quaternions", "continuous_quaternions"]

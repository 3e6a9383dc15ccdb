"""Rigid motion of a camera with a constant twist: the SE(3) exponential, finite at every input.

A point fixed in the world, seen from a camera moving with the twist ``nu = (v, omega)`` (written in
the camera frame), obeys ``dP/dt = -v - omega x P``. With ``W = [omega]_x`` and ``theta = t |omega|``
its solution is the screw motion (the exponential ``exp(-t nu^)`` of SE(3), Murray, Li & Sastry,
*A Mathematical Introduction to Robotic Manipulation*, eq. (2.36))

    P(t) = R(t) P(0) - J(t) v,
    R(t) = exp(-t W) = I - t a W + t^2 b W^2                        (Rodrigues' formula),
    J(t) = int_0^t exp(-s W) ds = t I - t^2 b W + t^3 c W^2,
    a = sin(theta) / theta,  b = (1 - cos(theta)) / theta^2,  c = (theta - sin(theta)) / theta^3.

``a``, ``b`` and ``c`` are even in ``theta`` and written without dividing by ``|omega|``:
``b = sinc(theta / 2)^2 / 2`` (from ``1 - cos = 2 sin^2(theta/2)``) and ``c`` by its Taylor series
below ``theta = 1``, where ``theta - sin(theta)`` would cancel; so ``omega = 0`` (pure translation),
``v = 0`` (pure rotation) and every input near them are exact to round-off.
"""

from __future__ import annotations

import math

import numpy as np

from robot.formulas import sinc

#: Terms of the series of ``c`` kept below ``theta^2 = 1``: the first one left out is ``1 / 23! < 1e-22``.
_SERIES_TERMS = 10
_C_SERIES = tuple((-1) ** k / math.factorial(2 * k + 3) for k in range(_SERIES_TERMS))


def screw_coefficients(theta2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(a, b, c)`` of the module docstring as functions of ``theta^2 = t^2 |omega|^2`` (array, any shape)."""
    theta2 = np.asarray(theta2, dtype=float)
    theta = np.sqrt(theta2)
    a = sinc(theta, np.sin, np.where)
    half = sinc(0.5 * theta, np.sin, np.where)
    b = 0.5 * half * half
    series = np.zeros_like(theta2)
    for coefficient in reversed(_C_SERIES):  # Horner in theta^2
        series = series * theta2 + coefficient
    with np.errstate(divide="ignore", invalid="ignore"):
        direct = (theta - np.sin(theta)) / (theta2 * theta)
    c = np.where(theta2 < 1.0, series, direct)
    return a, b, c


def cross_matrix(w) -> np.ndarray:
    """``[w]_x``, the matrix of ``p -> w x p``: shape ``w.shape[:-1] + (3, 3)``."""
    w = np.asarray(w, dtype=float)
    W = np.zeros(w.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2] = -w[..., 2], w[..., 1]
    W[..., 1, 0], W[..., 1, 2] = w[..., 2], -w[..., 0]
    W[..., 2, 0], W[..., 2, 1] = -w[..., 1], w[..., 0]
    return W


def point_motion(twist, t) -> tuple[np.ndarray, np.ndarray]:
    """``(R(t), -J(t) v)`` of the screw motion (module docstring): a fixed point's camera coordinates
    go from ``P`` to ``R P - J v`` after ``t`` seconds at the constant twist ``(..., 6)``."""
    twist = np.asarray(twist, dtype=float)
    t = np.asarray(t, dtype=float)[..., None, None]
    v, w = twist[..., :3], twist[..., 3:]
    a, b, c = screw_coefficients(np.sum(w * w, axis=-1) * t[..., 0, 0] ** 2)
    a, b, c = a[..., None, None], b[..., None, None], c[..., None, None]
    W = cross_matrix(w)
    W2 = W @ W
    eye = np.eye(3)
    R = eye - (t * a) * W + (t * t * b) * W2
    J = t * eye - (t * t * b) * W + (t * t * t * c) * W2
    return R, -np.einsum("...ij,...j->...i", J, v)


def transform_plane(normal, offset, R, p) -> tuple[np.ndarray, np.ndarray]:
    """The plane ``n . P + d = 0`` after the point map ``P -> R P + p``: ``n' = R n`` and ``d' = d - n' . p``."""
    n = np.einsum("...ij,...j->...i", R, np.asarray(normal, dtype=float))
    return n, np.asarray(offset, dtype=float) - np.sum(n * p, axis=-1)


def plane_motion(normal, offset, twist, t) -> tuple[np.ndarray, np.ndarray]:
    """The plane ``n . P + d = 0`` in camera coordinates after ``t`` seconds at the constant twist
    (:func:`transform_plane` of :func:`point_motion`)."""
    return transform_plane(normal, offset, *point_motion(twist, t))


def pose_step(twist, t) -> np.ndarray:
    """The camera's own motion over ``t`` at the constant twist, ``exp(t nu^)`` as a homogeneous ``(..., 4, 4)``:
    its pose goes from ``T`` to ``T @ pose_step(twist, t)`` (the inverse of :func:`point_motion`'s map)."""
    R, p = point_motion(twist, t)
    step = np.zeros(R.shape[:-2] + (4, 4))
    Rt = np.swapaxes(R, -1, -2)
    step[..., :3, :3] = Rt
    step[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, p)
    step[..., 3, 3] = 1.0
    return step


def mvtb_delta(v) -> np.ndarray:
    """MVTB's first-order pose step ``SE3.Delta(v) = trnorm(I + [v]^)`` (spatialmath's ``trnorm``: keep ``a``,
    ``n = o x a``, ``o = a x n``, columns normalized)."""
    T = np.eye(4)
    T[:3, :3] += np.array([[0, -v[5], v[4]], [v[5], 0, -v[3]], [-v[4], v[3], 0]])
    T[:3, 3] = v[:3]
    o, a = T[:3, 1], T[:3, 2]
    n = np.cross(o, a)
    o = np.cross(a, n)
    T[:3, :3] = np.column_stack([n / np.linalg.norm(n), o / np.linalg.norm(o), a / np.linalg.norm(a)])
    return T

"""Image lines in the ``(rho, theta)`` parametrization and the plane that holds each one.

A line of the image, ``X cos(theta) + Y sin(theta) = rho`` (``X, Y`` and ``rho`` in units of
``f``), is the trace of a 3-D line lying in a plane ``a x + b y + c z + d = 0`` of the camera frame
(``d != 0``: the plane misses the camera centre). Its interaction matrix (Espiau, Chaumette & Rives,
IEEE TRA 1992; Chaumette & Hutchinson, *Visual servo control II*, IEEE RAM 2007), with
``r = rho / f``, is

    lambda_theta = (a sin(theta) - b cos(theta)) / d
    lambda_rho   = (a r cos(theta) + b r sin(theta) + c) / d
    L_rho   = f (lambda_rho cos(theta), lambda_rho sin(theta), -lambda_rho r,
                 (1 + r^2) sin(theta), -(1 + r^2) cos(theta), 0)
    L_theta = (lambda_theta cos(theta), lambda_theta sin(theta), -lambda_theta r,
               -r cos(theta), -r sin(theta), -1)

It does not depend on which plane through the 3-D line is chosen (adding a multiple of the
interpretation plane ``(f cos(theta), f sin(theta), -rho) . P = 0`` changes neither lambda). The
plane is the depth-like state; it moves rigidly: ``dn/dt = -omega x n`` and ``dd/dt = n . v``
(``n = (a, b, c)``), from ``n . P + d = 0`` and ``dP/dt = -v - omega x P``.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from robot.checks import require_finite
from robot.features.base import Feature


class Lines(Feature):
    """Lines: ``s`` per line ``(rho, theta)``, depth-like state the plane ``(a, b, c, d)`` holding it (``d != 0``)."""

    name: ClassVar[str] = "lines"
    size: ClassVar[int] = 2
    depth_names: ClassVar[tuple[str, ...]] = ("a", "b", "c", "d")

    def interaction(self, s, depth, f: float = 1.0) -> np.ndarray:
        """``L`` of the module docstring, ``(..., 2n, 6)``, rows ``rho`` then ``theta`` per line."""
        s, plane = require_finite("s", s), require_finite("plane", depth)
        self.check_depth(plane)
        rho, theta = s[..., 0], s[..., 1]
        r, c, sn, lam_rho, lam_theta = _line_terms(rho, theta, plane, f)
        r, c, sn, lam_rho, lam_theta = np.broadcast_arrays(r, c, sn, lam_rho, lam_theta)
        L = np.zeros(r.shape + (2, 6))
        L[..., 0, 0], L[..., 0, 1], L[..., 0, 2] = f * lam_rho * c, f * lam_rho * sn, -f * lam_rho * r
        L[..., 0, 3], L[..., 0, 4] = f * (1 + r * r) * sn, -f * (1 + r * r) * c
        L[..., 1, 0], L[..., 1, 1], L[..., 1, 2] = lam_theta * c, lam_theta * sn, -lam_theta * r
        L[..., 1, 3], L[..., 1, 4], L[..., 1, 5] = -r * c, -r * sn, -1.0
        return L.reshape(L.shape[:-3] + (2 * L.shape[-3], 6))

    def rates(self, s, depth, twist, f):
        rho, theta = s[..., 0], s[..., 1]
        r, c, sn, lam_rho, lam_theta = _line_terms(rho, theta, depth, f)
        v, w = twist[..., :3], twist[..., 3:]
        vx, vy, vz, wx, wy, wz = (twist[..., k] for k in range(6))
        rho_dot = f * (lam_rho * (c * vx + sn * vy - r * vz) + (1 + r * r) * (sn * wx - c * wy))
        theta_dot = lam_theta * (c * vx + sn * vy - r * vz) - r * (c * wx + sn * wy) - wz
        n = depth[..., :3]
        n_dot = -np.cross(np.broadcast_to(w, n.shape), n)
        d_dot = np.sum(n * v, axis=-1, keepdims=True)
        return np.stack([rho_dot, theta_dot], axis=-1), np.concatenate([n_dot, d_dot], axis=-1)

    def check_depth(self, depth) -> None:
        plane = require_finite("plane", depth)
        if plane.shape[-1:] != (4,):
            raise ValueError(f"plane must have shape (..., 4) = (a, b, c, d), got shape {plane.shape}")
        if not (plane[..., 3] != 0).all():
            bad = np.argwhere(~(plane[..., 3] != 0))[0]
            raise ValueError(f"plane offset d must be nonzero (a plane through the camera centre holds no visible "
                             f"line's depth), got d[{', '.join(map(str, bad))}] = 0")


def _line_terms(rho, theta, plane, f):
    """``(r, cos(theta), sin(theta), lambda_rho, lambda_theta)`` of the module docstring."""
    a, b, c_, d = (plane[..., k] for k in range(4))
    r = rho / f
    c, sn = np.cos(theta), np.sin(theta)
    return r, c, sn, (a * r * c + b * r * sn + c_) / d, (a * sn - b * c) / d


def interpretation_normal(s, f: float = 1.0) -> np.ndarray:
    """Normal ``(f cos(theta), f sin(theta), -rho)`` of the plane through the camera centre and the line ``s``."""
    s = np.asarray(s, dtype=float)
    rho, theta = s[..., 0], s[..., 1]
    return np.stack([f * np.cos(theta), f * np.sin(theta), -rho], axis=-1)


def line_of_normal(m, f: float = 1.0, near=None) -> np.ndarray:
    """``(rho, theta)`` of the image line whose interpretation plane has the normal ``m`` ``(..., 3)``.

    ``m`` and ``-m`` give the same line with ``theta`` a half-turn apart and ``rho`` negated; with ``near``
    (angles ``(...)``) the sign is taken that puts ``theta`` within a quarter turn of it, and ``theta``
    on the branch nearest it.
    """
    m = require_finite("m", m)
    if near is not None:
        near = np.asarray(near, dtype=float)
        flip = m[..., 0] * np.cos(near) + m[..., 1] * np.sin(near) < 0
        m = np.where(flip[..., None], -m, m)
    theta = np.arctan2(m[..., 1], m[..., 0])
    if near is not None:
        theta = near + np.remainder(theta - near + np.pi, 2 * np.pi) - np.pi
    return np.stack([-f * m[..., 2] / np.hypot(m[..., 0], m[..., 1]), theta], axis=-1)


def image_line(P1, P2, f: float = 1.0, near=None) -> np.ndarray:
    """``(rho, theta)`` of the image of the 3-D line through the camera-frame points ``P1`` and ``P2`` ``(..., 3)``."""
    return line_of_normal(np.cross(require_finite("P1", P1), require_finite("P2", P2)), f, near)

r"""Exact closed-form flow of eq. (5)-(6), corrected and written to be finite everywhere.

Derivation
----------
Let a point have camera coordinates ``(x, y, z)`` (``x`` vertical, ``z``
along the optical axis), so that ``X = f x / z`` and ``Y = f y / z``. The
camera's reduced screw is ``(V_y, V_z, Omega_x) = J_r(theta) qdot`` (eq. (1))
and, for a fixed point, rigid motion gives ``dp/dt = -V - Omega x p``:

    dx/dt = 0
    dy/dt = -V_y + Omega_x z
    dz/dt = -V_z - Omega_x y

Dividing by ``z`` gives eq. (4) exactly, so solving this *linear* system in
``(y, z)`` solves eq. (4). With ``Omega_x = -(omega + varpi) = -A`` (``A`` is
``A_1`` of eq. (6)), the pan angle ``theta(t) = theta_k + varpi t``, and the
complex variable ``w = z + i y``:

    dw/dt = -i A w - (V_z + i V_y)
    V_z + i V_y = (v + i omega D_x) e^{-i theta(t)} + A (-C_y + i C_x)

(expand eq. (1): ``V_z = v cos(theta) + (D_x sin(theta) - C_y) omega - C_y varpi``,
``V_y = -v sin(theta) + (D_x cos(theta) + C_x) omega + C_x varpi``).
Shifting to the pan-platform frame, ``w' = w + C_x + i C_y`` (the point
seen from P), the constant term cancels:

    dw'/dt = -i A w' - g e^{-i varpi t},        g = (v + i omega D_x) e^{-i theta_k}

and variation of constants, using ``A - varpi = omega``, gives for
``tau = t - t_k``:

    w'(tau) = e^{-i A tau} [ w'_k - g tau phi1(i omega tau) ],
    phi1(x) = (e^x - 1) / x,
    tau phi1(i omega tau) = tau [ sinc(omega tau) + i (omega tau / 2) sinc(omega tau / 2)^2 ],

with ``sinc(u) = sin(u) / u``. Then ``z = Re w' - C_x``, ``y = Im w' - C_y``,
``Y = f y / z`` and ``X = X_k z_k / z`` (``x`` is constant: ``X z`` is invariant).

This form has no division by ``omega``, ``omega + varpi``, ``v`` or ``varpi``:
it is exact and finite at ``omega = 0`` (straight line: ``phi1(0) = 1``), at
``omega + varpi = 0`` (the camera does not rotate: the rotation is the
identity), at ``v = 0``, ``varpi = 0`` and all at once (identity flow).

Corrections to the printed equations
------------------------------------
For ``omega != 0``, expanding ``Re w'(tau)`` recovers the printed ``z(t)``
of eq. (6): ``z = c_1 sin(A tau) + c_2 cos(A tau) - D_x cos(theta(t)) +
(v/omega) sin(theta(t)) - C_x`` with ``c_2`` as printed, but with

    c_1 = Y_k z_k / f - D_x sin(theta_k) - (v/omega) cos(theta_k) + C_y

(the printed ``c_1`` has the opposite sign). The printed ``Y(t)`` divides
by ``A z`` and the printed ``z(t)`` by ``omega``: both are 0/0 at the
singular inputs, which the form above avoids. The text's ``L_(z) = (0, -1,
zY/f)`` also has a sign slip; eq. (4) (``-zY/f``) is right.

Depth crossing
--------------
``z(tau)`` is checked over the whole period, not only at its end: with
``L`` a bound on ``|dz/dtau|`` (``|V_z| + |A| |y|``, bounded through
``|w'(tau)| <= |w'_k| + |g| tau``), ``z > 0`` at both ends and
``z_k + z(dt) > L dt`` prove that ``z`` stays positive. Points failing this
cheap test are checked on 64 sub-intervals with the same bound.
"""

from __future__ import annotations

import math

import numpy as np

from estimators.base import DepthCrossingError, Estimator

_DENSE_SUBINTERVALS = 64


def _sinc_scalar(u: float) -> float:
    # sin(u)/u is correctly rounded to ~1 ulp for every u != 0, subnormals included.
    return math.sin(u) / u if u != 0.0 else 1.0


def _sinc_array(u):
    return np.sinc(u / np.pi)


def flow_coefficients(v, w, p, theta, dt, Dx, Cx, Cy, sin, cos, sinc):
    """Coefficients of the exact one-period map, eq. (6) in the stable form of the module docstring.

    Written once for scalars (``math``) and arrays (``numpy``): the one-sample
    path is dominated by per-call overhead, which ``math`` avoids. The map is
    affine in ``(z, y)`` with ``y = Y z / f``::

        z(dt) = ca z + sa y + bz,      y(dt) = -sa z + ca y + by

    Returns ``(ca, sa, bz, by, A, gnorm)``, ``A = omega + varpi`` and
    ``gnorm = |v + i omega Dx|`` (for the depth-crossing bound).
    """
    A = w + p
    phi = w * dt
    half = 0.5 * phi
    sh = sinc(half)
    e_re = dt * sinc(phi)  # Re of tau phi1(i omega tau)
    e_im = dt * half * sh * sh  # Im of tau phi1(i omega tau) = (1 - cos(phi)) / omega
    c, s = cos(theta), sin(theta)
    g_re = v * c + w * Dx * s
    g_im = w * Dx * c - v * s
    d_re = g_re * e_re - g_im * e_im
    d_im = g_re * e_im + g_im * e_re
    ca, sa = cos(A * dt), sin(A * dt)
    bz = ca * (Cx - d_re) + sa * (Cy - d_im) - Cx
    by = ca * (Cy - d_im) - sa * (Cx - d_re) - Cy
    return ca, sa, bz, by, A, (g_re * g_re + g_im * g_im) ** 0.5


def exact_flow(psi, qdot, theta, dt, Dx, Cx, Cy, f, check_depth: bool = True) -> np.ndarray:
    """Exact ``psi(t_k + dt)`` of eq. (5)-(6) (stable form); ``psi`` ``(B, 3n)``, ``qdot`` ``(B|1, 3)``,
    ``theta``, ``dt`` ``(B|1,)``, already validated.

    Raises :class:`~estimators.base.DepthCrossingError` if a depth reaches 0 within the period.
    """
    B, n3 = psi.shape
    n = n3 // 3
    if qdot.shape[0] == 1 and theta.shape[0] == 1 and dt.shape[0] == 1:
        v, w, p = (float(q) for q in qdot[0])
        ca, sa, bz, by, A, gnorm = flow_coefficients(
            v, w, p, float(theta[0]), float(dt[0]), Dx, Cx, Cy, math.sin, math.cos, _sinc_scalar
        )
        tau = float(dt[0])
    else:
        ca, sa, bz, by, A, gnorm = (
            np.broadcast_to(c, (B,))[:, None]
            for c in flow_coefficients(
                qdot[:, 0], qdot[:, 1], qdot[:, 2], theta, dt, Dx, Cx, Cy, np.sin, np.cos, _sinc_array
            )
        )
        v, w = qdot[:, 0:1], qdot[:, 1:2]
        tau = dt[:, None]
    X, Y, z = psi[:, 0 : 2 * n : 2], psi[:, 1 : 2 * n : 2], psi[:, 2 * n :]
    out = np.empty_like(psi)
    z1, Y1, X1 = out[:, 2 * n :], out[:, 1 : 2 * n : 2], out[:, 0 : 2 * n : 2]
    # z1 = z (ca + sa Y / f) + bz
    np.multiply(Y, sa / f, out=z1)
    z1 += ca
    z1 *= z
    z1 += bz
    # Y1 = f y1 / z1 with f y1 = z (ca Y - sa f) + f by
    np.multiply(Y, ca, out=Y1)
    Y1 -= sa * f
    Y1 *= z
    Y1 += f * by
    Y1 /= z1
    # X z is invariant over the period (x_c is constant).
    np.multiply(X, z, out=X1)
    X1 /= z1
    if check_depth:
        _check_depth_within_period(psi, out, qdot, theta, dt, Dx, Cx, Cy, f, v, w, A, gnorm, tau)
    return out


def _check_depth_within_period(psi, out, qdot, theta, dt, Dx, Cx, Cy, f, v, w, A, gnorm, tau):
    """Prove ``z > 0`` over the period with a Lipschitz bound, or find where it fails.

    ``|dz/dtau| = |V_z - A y| <= |v| + |omega Dx| + |A| (2 |Cy| + |w'_k| + |g| tau)``
    since rotation keeps ``|w'|`` and ``|phi1(i x)| <= 1``; a function with
    that slope bound and end values ``z_a``, ``z_b`` stays above
    ``(z_a + z_b - L h) / 2`` on an interval of length ``h``.
    """
    n = psi.shape[1] // 3
    z, Y, z1 = psi[:, 2 * n :], psi[:, 1 : 2 * n : 2], out[:, 2 * n :]
    if not (z1 > 0).all():
        return  # the end depth is reported by the base class's result check
    radius = z * (1.0 + np.abs(Y) / f) + (abs(Cx) + abs(Cy))  # >= |w'_k| per point
    slope = np.abs(v) + np.abs(w) * abs(Dx) + np.abs(A) * (2.0 * abs(Cy) + radius + gnorm * tau)
    suspect = z + z1 <= slope * tau
    if not suspect.any():
        return
    B = psi.shape[0]
    rows = np.unique(np.nonzero(suspect)[0])
    K1 = _DENSE_SUBINTERVALS + 1
    h = np.broadcast_to(dt, (B,))[rows] / _DENSE_SUBINTERVALS
    sub_dt = (h[:, None] * np.arange(K1)).reshape(-1)
    sub_dt[sub_dt == 0.0] = np.finfo(float).tiny  # tau = 0 is the start point itself
    zs = exact_flow(
        np.repeat(psi[rows], K1, axis=0),
        np.repeat(np.broadcast_to(qdot, (B, 3))[rows], K1, axis=0),
        np.repeat(np.broadcast_to(theta, (B,))[rows], K1),
        sub_dt,
        Dx, Cx, Cy, f,
        check_depth=False,
    )[:, 2 * n :].reshape(rows.size, K1, n)
    slope_rows = np.broadcast_to(slope, z.shape)[rows]
    bound = zs[:, :-1] + zs[:, 1:] - slope_rows[:, None, :] * h[:, None, None]
    crossing = ((zs <= 0).any(axis=1)) | (bound <= 0).any(axis=1)
    if crossing.any():
        r, i = np.argwhere(crossing)[0]
        b = int(rows[r])
        raise DepthCrossingError(
            f"depth of point {i} (sample {b}) reaches 0 within the period (dt = {float(h[r]) * _DENSE_SUBINTERVALS!r} s, "
            f"z_k = {psi[b, 2 * n + i]!r}, min sampled z = {zs[r, :, i].min()!r}): "
            "the point crosses the camera plane",
            rows[np.nonzero(crossing)[0]],
            np.nonzero(crossing)[1],
        )


class ExactEstimator(Estimator):
    """The paper's exact solution of eq. (5)-(6), corrected and stable at every singular input."""

    name = "exact"
    order = None
    exact = True
    batched = True
    differentiable = False
    provides_covariance = False

    def _propagate(self, psi, qdot, theta, dt):
        g = self.geometry
        return exact_flow(psi, qdot, theta, dt, g.Dx, g.Cx, g.Cy, self.f)

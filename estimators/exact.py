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

from estimators._checks import DepthCrossingError, check_inputs, check_result, in_domain, screen_single_sample
from estimators.base import Estimator, FastPath
from estimators.jacobians import central_input_jacobians
from robot.formulas import sinc

_DENSE_SUBINTERVALS = 64


#: :func:`robot.formulas.sinc` of one Python float (its defaults are ``math``'s).
sinc_scalar = sinc


def sinc_array(u):
    """:func:`robot.formulas.sinc` element-wise on an array of any shape, without a 0/0 warning."""
    return sinc(np.asarray(u, dtype=float), np.sin, np.where)


def depth_slope(v, w, A, gnorm, dt, reach, Dx, Cy):
    """Bound ``L`` on ``|dz/dtau|`` over the period for a point within ``reach`` of the pan axis P.

    ``L = |v| + |omega Dx| + |A| (2 |Cy| + reach + |g| dt)``: rotation keeps ``|w'|`` and
    ``|phi1(i x)| <= 1`` (module docstring, depth crossing; :func:`check_depth_within_period`).
    The depth screens take ``reach = |Cx| + |Cy|`` and fold the point's own ``|w'_k|`` into their
    per-point terms. Written with ``abs`` for floats, numpy, JAX and numba alike.
    """
    return abs(v) + abs(w) * abs(Dx) + abs(A) * (2 * abs(Cy) + reach + gnorm * dt)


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
    e_re = dt * sh * cos(half)  # Re of tau phi1(i omega tau) = sin(phi) / omega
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


_CHUNK = 4096  # samples per block: keeps the temporaries of the batched map in cache


def exact_flow(psi, qdot, theta, dt, Dx, Cx, Cy, f, check_depth: bool = True) -> np.ndarray:
    """Exact ``psi(t_k + dt)`` of eq. (5)-(6) in the stable form of the module docstring.

    ``psi`` ``(B, 3n)``, ``qdot`` ``(B|1, 3)``, ``theta`` and ``dt`` ``(B|1,)``, already
    validated (finite, ``z > 0``, ``dt > 0``). Raises
    :class:`~estimators.base.DepthCrossingError` if a depth reaches 0 within the period, or
    (``check_depth``) if the result is not finite with ``z > 0``.
    """
    B, n3 = psi.shape
    out = np.empty_like(psi)
    suspect = np.zeros(B, dtype=bool) if check_depth else None
    bad = False
    # Block by block, coefficients included: every temporary stays in cache.
    for lo in range(0, B, _CHUNK):
        blk = slice(lo, min(lo + _CHUNK, B))
        q, th, T = (x[blk] if x.shape[0] == B else x for x in (qdot, theta, dt))
        # A depth that reaches 0 divides by 0 here; it is reported below, not returned.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            _apply_map(psi[blk], out[blk], q, th, T, Dx, Cx, Cy, f, None if suspect is None else suspect[blk])
        # The result check of Estimator.propagate (FastPath.result_checked), on the block while it is in cache.
        bad = bad or (check_depth and not in_domain(out[blk]))
    if check_depth and suspect.any():
        check_depth_within_period(psi, qdot, theta, dt, Dx, Cx, Cy, f, np.nonzero(suspect)[0])
    if bad:
        check_result(out, psi, qdot, theta, dt)
    return out


def _apply_map(p, o, qdot, theta, dt, Dx, Cx, Cy, f, suspect):
    """:func:`exact_flow` on one block of ``m`` samples, written into ``o``; flags in ``suspect`` the
    samples failing the depth screen (``None``: no screen).

    The block is worked on transposed, ``(3n, m)``, so that numpy's inner loops run along the ``m``
    samples (with the ``n = 9`` points as the inner axis, per-row overhead dominated); one transposed
    copy in and one out cost less than gathering ``X``, ``Y`` and ``z`` apart.
    """
    m, n3 = p.shape
    n = n3 // 3
    ca, sa, bz, by, A, gnorm = flow_coefficients(
        qdot[:, 0], qdot[:, 1], qdot[:, 2], theta, dt, Dx, Cx, Cy, np.sin, np.cos, sinc_array
    )
    pT = p.T.copy()
    X, Y, z = pT[0 : 2 * n : 2], pT[1 : 2 * n : 2], pT[2 * n :]
    # z1 = z (ca + sa Y / f) + bz
    z1 = Y * (sa / f)
    z1 += ca
    z1 *= z
    z1 += bz
    if suspect is not None:
        # Depth screen (see check_depth_within_period), rearranged as z1 > k0 + z (k1 + k2 |Y|).
        absA = np.abs(A)
        k0 = depth_slope(qdot[:, 0], qdot[:, 1], A, gnorm, dt, abs(Cx) + abs(Cy), Dx, Cy) * dt
        r = np.abs(Y)
        r *= absA * dt / f
        r += absA * dt - 1.0
        r *= z
        r += k0
        suspect[...] = (z1 <= r).any(axis=0)
    # Y1 = f y1 / z1 with f y1 = z (ca Y - sa f) + f by
    Y *= ca
    Y -= sa * f
    Y *= z
    Y += f * by
    Y /= z1
    # X z is invariant over the period (x_c is constant).
    X *= z
    X /= z1
    z[...] = z1
    o[...] = pT.T


def exact_flow_single(psi, qdot, theta, dt, Dx, Cx, Cy, f) -> np.ndarray | None:
    """One sample of :func:`exact_flow` on Python floats, its arguments as ``propagate`` got them.

    The same map, without numpy's per-call overhead, which dominates at ``n = 9``; the arguments are
    screened by :func:`~estimators._checks.screen_single_sample`. Returns a new array, or ``None`` when
    the screen does not accept them, the depth screen cannot prove ``z > 0`` over the period, or the
    result overflows: the caller then takes the checked array path, which reports it.
    """
    args = screen_single_sample(psi, qdot, theta, dt)
    if args is None:
        return None
    psi, (v, w, p), theta, dt = args
    n2 = 2 * (len(psi) // 3)
    ca, sa, bz, by, A, gnorm = flow_coefficients(v, w, p, theta, dt, Dx, Cx, Cy, math.sin, math.cos, sinc_scalar)
    # Depth screen of check_depth_within_period, per point: z + z1 > (L0 + |A| z (1 + |Y| / f)) dt,
    # rearranged as z1 > k0 + z (k1 + k2 |Y|).
    k1 = abs(A) * dt - 1.0
    k2 = abs(A) * dt / f
    k0 = depth_slope(v, w, A, gnorm, dt, abs(Cx) + abs(Cy), Dx, Cy) * dt
    sa_times_f, sa_over_f, f_times_by = sa * f, sa / f, f * by
    i = 0
    # in place on the list, point by point: no per-point allocation
    for z in psi[n2:]:
        Y = psi[i + 1]
        z1 = z * (ca + sa_over_f * Y) + bz
        if z1 <= k0 + z * (k1 + k2 * abs(Y)) or z1 <= 0.0:
            return None
        psi[i] = psi[i] * z / z1
        psi[i + 1] = (z * (ca * Y - sa_times_f) + f_times_by) / z1
        psi[n2 + (i >> 1)] = z1
        i += 2
    return np.array(psi, np.float64) if math.isfinite(sum(psi)) else None  # an overflow: the array path reports it


def check_depth_within_period(psi, qdot, theta, dt, Dx, Cx, Cy, f, rows):
    """Decide, for the samples ``rows`` that the cheap screen could not clear, whether a depth reaches 0.

    ``|dz/dtau| = |V_z - A y| <= L = |v| + |omega Dx| + |A| (2 |Cy| + |w'_k| + |g| dt)``
    since rotation keeps ``|w'|`` and ``|phi1(i x)| <= 1``. A function with that
    slope bound and end values ``z_a``, ``z_b`` stays above ``(z_a + z_b - L h) / 2``
    on an interval of length ``h``: the period is cut into 64 sub-intervals and
    a point is reported if it is sampled at ``z <= 0`` or cannot be cleared on
    some sub-interval (it then comes within ``L dt / 128`` of the camera plane).
    """
    B, n3 = psi.shape
    n = n3 // 3
    q = np.broadcast_to(qdot, (B, 3))[rows]
    th = np.broadcast_to(theta, (B,))[rows]
    T = np.broadcast_to(dt, (B,))[rows]
    p0 = psi[rows]
    K1 = _DENSE_SUBINTERVALS + 1
    h = T / _DENSE_SUBINTERVALS
    sub_dt = (h[:, None] * np.arange(K1)).reshape(-1)
    sub_dt[sub_dt == 0.0] = np.finfo(float).tiny  # tau = 0 is the start point itself
    zs = exact_flow(
        np.repeat(p0, K1, axis=0), np.repeat(q, K1, axis=0), np.repeat(th, K1), sub_dt, Dx, Cx, Cy, f, check_depth=False
    )[:, 2 * n :].reshape(rows.size, K1, n)
    z, Y = p0[:, 2 * n :], p0[:, 1 : 2 * n : 2]
    A = q[:, 1:2] + q[:, 2:3]
    gnorm = np.hypot(q[:, 0:1], q[:, 1:2] * Dx)
    radius = z * (1.0 + np.abs(Y) / f) + (abs(Cx) + abs(Cy))
    slope = depth_slope(q[:, 0:1], q[:, 1:2], A, gnorm, T[:, None], radius, Dx, Cy)
    bound = zs[:, :-1] + zs[:, 1:] - slope[:, None, :] * h[:, None, None]
    crossing = (zs <= 0).any(axis=1) | (bound <= 0).any(axis=1)
    if crossing.any():
        # the first sample concerned, and in it the point sampled nearest to (or behind) the camera
        r = int(np.flatnonzero(crossing.any(axis=1))[0])
        zmin = zs[r].min(axis=0)
        i = int(min(np.flatnonzero(crossing[r]), key=lambda k: zmin[k]))
        facts = (f"depth of point {i} (sample {int(rows[r])})", f"(dt = {float(T[r])!r} s, z_k = {float(p0[r, 2 * n + i])!r}, "
                 f"min sampled z = {float(zmin[i])!r})")
        if zmin[i] <= 0:
            message = f"{facts[0]} reaches 0 within the period {facts[1]}: the point crosses the camera plane"
        else:  # a sub-interval's slope bound failed: its end points sample z <= L h / 2
            message = (f"{facts[0]} comes within {float(slope[r, i] * h[r] / 2):.3g} m of the camera plane within the "
                       f"period {facts[1]}: too near for the slope bound to prove it stays in front, so it is reported")
        raise DepthCrossingError(message, rows[np.nonzero(crossing)[0]], np.nonzero(crossing)[1])


class ExactEstimator(Estimator):
    """The paper's exact solution of eq. (5)-(6), corrected and stable at every singular input."""

    name = "exact"
    order = None
    exact = True
    batched = True
    differentiable = False
    provides_covariance = False
    # exact_flow checks each block's result while it is in cache; one sample goes on Python floats, its
    # arguments as given: the screen and the map in one pass cost ~5 us at n = 9, ~30 us by arrays.
    _fast_path = FastPath(result_checked=True, single_sample="raw")

    def _propagate_one(self, psi, qdot, theta, dt):
        g = self.geometry
        return exact_flow_single(psi, qdot, theta, dt, g.Dx, g.Cx, g.Cy, self.f)

    def _propagate(self, psi, qdot, theta, dt):
        g = self.geometry
        return exact_flow(psi, qdot, theta, dt, g.Dx, g.Cx, g.Cy, self.f)

    def state_jacobian(self, psi, qdot, theta, dt) -> np.ndarray:
        """``F = d Phi / d psi`` ``(3n, 3n)`` of the exact flow, eq. (5)-(6), analytic (the filters' linearization):
        ``X1 = X z / z1``, ``Y1 = N / z1``, ``z1 = z (ca + sa Y / f) + bz`` with ``N = z (ca Y - sa f) + f by``."""
        psi2, qdot2, theta2, dt2, single = check_inputs(psi, qdot, theta, dt)
        if not single:
            raise ValueError(f"psi must have shape (3n,) for a Jacobian, got shape {np.shape(psi)}")
        p, g, f = psi2[0], self.geometry, self.f
        v, w, pan = (float(x) for x in qdot2[0])
        ca, sa, bz, by, _, _ = flow_coefficients(v, w, pan, float(theta2[0]), float(dt2[0]), g.Dx, g.Cx, g.Cy,
                                                 math.sin, math.cos, sinc_scalar)
        n = p.size // 3
        X, Y, z = p[0 : 2 * n : 2], p[1 : 2 * n : 2], p[2 * n :]
        z1 = z * (ca + sa * Y / f) + bz
        N = z * (ca * Y - sa * f) + f * by  # f y1
        dz1_dY, dz1_dz = z * sa / f, ca + sa * Y / f
        dN_dY, dN_dz = z * ca, ca * Y - sa * f
        F = np.zeros((3 * n, 3 * n))
        i = np.arange(n)
        ix, iy, iz = 2 * i, 2 * i + 1, 2 * n + i
        F[ix, ix] = z / z1
        F[ix, iy] = -X * z * dz1_dY / z1**2
        F[ix, iz] = X / z1 - X * z * dz1_dz / z1**2
        F[iy, iy] = (dN_dY * z1 - N * dz1_dY) / z1**2
        F[iy, iz] = (dN_dz * z1 - N * dz1_dz) / z1**2
        F[iz, iy] = dz1_dY
        F[iz, iz] = dz1_dz
        return F

    def input_jacobians(self, psi, qdot, theta, dt) -> tuple[np.ndarray, np.ndarray]:
        """``G = d Phi / d qdot`` ``(3n, 3)`` and ``g_T = d Phi / d T`` ``(3n,)``: central differences of the exact
        flow without its depth check (a step away, a state next to the bound may no longer be cleared)."""
        g = self.geometry
        return central_input_jacobians(
            lambda p, q, th, T: exact_flow(p, q, th, T, g.Dx, g.Cx, g.Cy, self.f, check_depth=False), psi, qdot, theta, dt)

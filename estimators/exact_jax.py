"""``exact-jax``: the stable closed form of :mod:`estimators.exact` in JAX, jit-compiled and vmapped.

The coefficients of the one-period map are the same function as in the numpy
estimator (:func:`estimators.exact.flow_coefficients`, written once for any
array module), evaluated with ``jax.numpy``; only the per-point affine map is
restated here (:func:`_map`, one code path for one sample and for batches).
Everything runs in float64.

float64 without surprises: JAX's ``jax_enable_x64`` flag is global and off by
default. This module never flips it; every computation here runs inside
``jax.enable_x64(True)``, a thread-local context manager, so a user's own JAX
code keeps whatever precision it had. To use :func:`flow` or
:func:`rollout` in your own JAX code, call them inside ``jax.enable_x64(True)``
(or set ``JAX_ENABLE_X64=1`` before importing JAX).

JAX is imported lazily (about 1 s): importing :mod:`estimators` does not import it.
"""

from __future__ import annotations

import functools

import numpy as np

from estimators.base import Estimator, FastPath
from estimators.exact import check_depth_within_period, depth_slope, flow_coefficients


@functools.cache
def jax_modules():
    import jax
    import jax.numpy as jnp

    return jax, jnp


def _sinc(u):
    """:func:`robot.formulas.sinc` through JAX's library ``jnp.sinc`` (within 2 ulps of it for ``|u| <= 1``),
    not the shared formula: its derivatives are right to every order at ``u = 0``, where a ``where`` cuts
    the second one."""
    _, jnp = jax_modules()
    return jnp.sinc(u / jnp.pi)


def _map(psi, qdot, theta, dt, params):
    """The per-point affine map on any leading batch shape: ``(X1, Y1, z1, suspect)``.

    ``suspect`` is True where the depth screen of :mod:`estimators.exact` cannot
    prove ``z > 0`` over the period.
    """
    _, jnp = jax_modules()
    Dx, Cx, Cy, f = params
    n = psi.shape[-1] // 3
    X, Y, z = psi[..., 0 : 2 * n : 2], psi[..., 1 : 2 * n : 2], psi[..., 2 * n :]
    v, w, p = qdot[..., 0], qdot[..., 1], qdot[..., 2]
    coeffs = flow_coefficients(v, w, p, theta, dt, Dx, Cx, Cy, jnp.sin, jnp.cos, _sinc)
    ca, sa, bz, by, A, gnorm = (jnp.expand_dims(c, -1) for c in coeffs)
    dtn = jnp.expand_dims(dt, -1)
    z1 = z * (ca + sa * Y / f) + bz
    Y1 = (z * (ca * Y - sa * f) + f * by) / z1
    X1 = X * z / z1
    absA = jnp.abs(A)
    slope0 = depth_slope(jnp.expand_dims(v, -1), jnp.expand_dims(w, -1), A, gnorm, dtn, abs(Cx) + abs(Cy), Dx, Cy)
    suspect = jnp.any(z1 <= slope0 * dtn + z * (absA * dtn - 1.0 + absA * dtn / f * jnp.abs(Y)), axis=-1)
    return X1, Y1, z1, suspect


def flow(psi, qdot, theta, dt, params):
    """One sample: ``psi(t_k + dt)`` of eq. (5)-(6), stable form; ``params = (Dx, Cx, Cy, f)``.

    Returns ``(psi1, suspect)``; differentiable in every argument.
    """
    _, jnp = jax_modules()
    X1, Y1, z1, suspect = _map(psi, qdot, theta, dt, params)
    return jnp.concatenate([jnp.stack([X1, Y1], axis=-1).reshape(-1), z1]), suspect


@functools.cache
def batched_kernel():
    """``jit(vmap(_map))`` over samples; components out, interleaved by numpy.

    Fusing the interleave into the kernel made XLA recompute the per-sample
    coefficients for every output element (4x slower).
    """
    jax, _ = jax_modules()
    return jax.jit(jax.vmap(_map, in_axes=(0, 0, 0, 0, None)))


@functools.cache
def single_kernel():
    """One sample, jitted: ``x = [psi (3n), qdot (3), theta, dt]`` in one array, ``[psi1 (3n), suspect]`` out.

    One array each way: JAX's per-call cost is per argument converted (~40 us for the
    four arrays of :func:`batched_kernel` with one sample, ~20 us for this one).
    """
    jax, jnp = jax_modules()

    def one(x, params):
        n3 = x.shape[0] - 5
        psi1, suspect = flow(x[:n3], x[n3 : n3 + 3], x[n3 + 3], x[n3 + 4], params)
        return jnp.concatenate([psi1, suspect[None].astype(x.dtype)])

    return jax.jit(one)


#: Samples per call of the batched kernel: at B = 1e6 a single call takes ~82,000 page faults
#: (XLA's temporaries, ~320 MiB fresh each call); slices of 1e5 reuse their memory.
SLICE = 100_000


def rollout(psi0, qdots, thetas, dts, params):
    """Reconstructed ``psi`` after each of ``m`` periods of loss: ``(m, 3n)``, through a ``lax.scan``.

    ``qdots`` ``(m, 3)`` are the velocities the estimator is given, ``thetas``
    ``(m,)`` the pan angles it reads at the start of each period (eq. 5: known
    from the encoder), ``dts`` ``(m,)`` the periods it assumes and
    ``params = (Dx, Cx, Cy, f)`` its calibration. Differentiate it with ``jax.jacfwd``.
    """
    jax, _ = jax_modules()

    def step(psi, inputs):
        q, theta, dt = inputs
        psi1, _ = flow(psi, q, theta, dt, params)
        return psi1, psi1

    _, trajectory = jax.lax.scan(step, psi0, (qdots, thetas, dts))
    return trajectory


class ExactJaxEstimator(Estimator):
    """The exact flow in JAX (float64, ``jit(vmap(...))``); same numbers as ``exact`` to ~1e-15."""

    name = "exact-jax"
    order = None
    exact = True
    batched = True
    differentiable = True
    provides_covariance = False
    _fast_path = FastPath(single_sample=True)  # one sample through single_kernel: one array in, one out

    def _propagate_one(self, psi, qdot, theta, dt):
        jax, _ = jax_modules()
        g = self.geometry
        with jax.enable_x64(True):
            out = np.asarray(single_kernel()(np.array(psi + qdot + [theta, dt]), (g.Dx, g.Cx, g.Cy, self.f)))
        psi1 = out[:-1]
        n = psi1.size // 3
        # the screen failed, or the result left the domain: the array path decides and reports
        if out[-1] or not (np.isfinite(out[-1] + psi1.sum()) and psi1[2 * n :].min() > 0):
            return None
        return psi1

    def _propagate(self, psi, qdot, theta, dt):
        jax, jnp = jax_modules()
        B = psi.shape[0]
        g = self.geometry
        n = psi.shape[1] // 3
        out = np.empty_like(psi)
        suspect = np.empty(B, dtype=bool)
        q, th, T = np.broadcast_to(qdot, (B, 3)), np.broadcast_to(theta, (B,)), np.broadcast_to(dt, (B,))
        with jax.enable_x64(True):
            for lo in range(0, B, SLICE):
                s = slice(lo, min(lo + SLICE, B))
                X1, Y1, z1, sus = batched_kernel()(jnp.asarray(psi[s]), jnp.asarray(q[s]), jnp.asarray(th[s]),
                                                   jnp.asarray(T[s]), (g.Dx, g.Cx, g.Cy, self.f))
                o = out[s]
                o[:, 0 : 2 * n : 2], o[:, 1 : 2 * n : 2], o[:, 2 * n :] = X1, Y1, z1
                suspect[s] = np.asarray(sus)
        if suspect.any():
            check_depth_within_period(psi, qdot, theta, dt, g.Dx, g.Cx, g.Cy, self.f, np.flatnonzero(suspect))
        return out

"""``exact-numba``: the stable closed form of :mod:`estimators.exact` as one compiled loop over samples.

An optional extra (``pip install "visloss[fast]"``): registered only where numba
is installed; numpy's ``exact`` stays the default and the reference.

Why a compiled loop: numpy runs the one-period map as ~13 passes over
``(9, B)`` arrays and cannot fuse them (about 5e7 point-steps/s on 2 cores);
one ``prange`` loop over samples computes each sample's coefficients once,
in registers, and writes the result in the same pass. The coefficients are
the very function of the numpy estimator
(:func:`estimators.exact.flow_coefficients`, compiled here with ``math``'s
sine and cosine), and the per-point map repeats :func:`estimators.exact._apply_map`
operation for operation, so both give the same numbers (tested to 1e-15
absolute; bit for bit observed where numpy's sine is libm's).

Checks kept, fused into the loop: an entry of ``psi`` that is not finite, or
a depth not > 0, is reported by :func:`estimators.base.check_psi_values`
(the message ``propagate``'s own test gives; ``FastPath.inputs_checked`` spares that
test's two passes over the batch); the depth screen of
:func:`estimators.exact.check_depth_within_period` flags a sample that it
cannot clear (the numpy decision then runs on those samples alone); and a
result that is not finite with ``z > 0`` is reported by
:func:`estimators.base.check_result`, naming the sample.

Threads: the ``prange`` loop runs on numba's threading layer (GNU OpenMP where it is the one found).
GNU OpenMP is not fork-safe: a process that has run a batch of ``SERIAL_BELOW`` samples or more must
not ``fork()`` and run one again in the child (numba terminates the child). Start worker processes
with ``spawn``, as ``visloss compare`` and the Dask sweeps do, or set ``NUMBA_THREADING_LAYER``
(``tbb`` is fork-safe and thread-safe; ``workqueue`` is fork-safe but not thread-safe).

Compilation (~3 s) happens once per machine: ``cache=True`` stores the
machine code beside this module (or in numba's user cache directory), so a
new process loads it in a fraction of a second. Below ``SERIAL_BELOW``
samples the same loop runs compiled without threads (no thread-pool
wake-up); one sample takes a compiled copy of ``exact``'s path on Python
floats, the same operations in the same order.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from estimators.base import FastPath, check_psi_values, check_result, single_sample_arrays
from estimators.exact import ExactEstimator, check_depth_within_period, depth_slope, flow_coefficients
from robot import formulas

#: Batches smaller than this run the single-threaded build of the loop.
SERIAL_BELOW = 512
# per-sample flags: the depth screen could not clear it / its result left the domain / an input entry is
# not finite or a depth not > 0
SUSPECT, BAD, BAD_INPUT = 1, 2, 4

_sin = numba.njit(cache=True)(lambda u: math.sin(u))
_cos = numba.njit(cache=True)(lambda u: math.cos(u))
_where = numba.njit(cache=True)(formulas.choose)
_sinc_formula = numba.njit(cache=True)(formulas.sinc)
_sinc = numba.njit(cache=True)(lambda u: _sinc_formula(u, _sin, _where))
_depth_slope = numba.njit(cache=True, error_model="numpy")(depth_slope)
_coefficients = numba.njit(cache=True, error_model="numpy")(flow_coefficients)


@numba.njit(cache=True, error_model="numpy")
def _flow_sample(b, v, w, p, th, T, psi, Dx, Cx, Cy, f, out):
    """:func:`estimators.exact.exact_flow` for sample ``b`` (``v, w, p``, ``th``, ``T``: its velocities,
    pan angle and period) written into ``out[b]``; returns its flags, SUSPECT | BAD."""
    n = psi.shape[1] // 3
    ca, sa, bz, by, A, gnorm = _coefficients(v, w, p, th, T, Dx, Cx, Cy, _sin, _cos, _sinc)
    absA = abs(A)
    # depth screen, as in exact._apply_map: z1 > k0 + z (k1 + k2 |Y|)
    k0 = _depth_slope(v, w, A, gnorm, T, abs(Cx) + abs(Cy), Dx, Cy) * T
    k2, k1 = absA * T / f, absA * T - 1.0
    sa_over_f, sa_times_f, f_times_by = sa / f, sa * f, f * by
    flag = 0
    for i in range(n):
        X, Y, z = psi[b, 2 * i], psi[b, 2 * i + 1], psi[b, 2 * n + i]
        if not (z > 0.0 and math.isfinite(X) and math.isfinite(Y) and math.isfinite(z)):
            flag |= BAD_INPUT
        z1 = (Y * sa_over_f + ca) * z + bz  # z1 = z (ca + sa Y / f) + bz
        if z1 <= (abs(Y) * k2 + k1) * z + k0:
            flag |= SUSPECT
        Y1 = ((Y * ca - sa_times_f) * z + f_times_by) / z1  # Y1 = f y1 / z1
        X1 = X * z / z1  # X z is invariant over the period
        if not (z1 > 0.0 and math.isfinite(z1) and math.isfinite(X1) and math.isfinite(Y1)):
            flag |= BAD
        out[b, 2 * i], out[b, 2 * i + 1], out[b, 2 * n + i] = X1, Y1, z1
    return flag


# Two functions, not two builds of one: numba's cache keys a build by the function's name and line,
# not by ``parallel``, so one function built both ways loads whichever build was cached first.
@numba.njit(parallel=True, cache=True, error_model="numpy")
def _loop_threads(psi, qdot, theta, dt, Dx, Cx, Cy, f, out, flags):
    """:func:`_flow_sample` for every sample, in a ``prange``; a broadcast argument is read at row 0."""
    B = psi.shape[0]
    # 0 or 1 as strides (``b if per_q else 0`` unifies the loop index with 0 as a float: no parallel build)
    sq, sth, sdt = int(qdot.shape[0] == B), int(theta.shape[0] == B), int(dt.shape[0] == B)
    for b in numba.prange(B):
        q = b * sq
        flags[b] = _flow_sample(b, qdot[q, 0], qdot[q, 1], qdot[q, 2], theta[b * sth], dt[b * sdt], psi, Dx, Cx, Cy, f, out)


@numba.njit(cache=True, error_model="numpy")
def _loop_serial(psi, qdot, theta, dt, Dx, Cx, Cy, f, out, flags):
    """:func:`_loop_threads` without threads, for small batches (no thread-pool wake-up)."""
    B = psi.shape[0]
    sq, sth, sdt = int(qdot.shape[0] == B), int(theta.shape[0] == B), int(dt.shape[0] == B)
    for b in range(B):
        q = b * sq
        flags[b] = _flow_sample(b, qdot[q, 0], qdot[q, 1], qdot[q, 2], theta[b * sth], dt[b * sdt], psi, Dx, Cx, Cy, f, out)


@numba.njit("Tuple((float64[::1], boolean))(float64[::1], float64[::1], float64, float64, float64, float64, float64, float64)",
            cache=True, error_model="numpy")
def _flow_single(psi, qdot, theta, dt, Dx, Cx, Cy, f):
    """One sample through :func:`_flow_sample`, with the checks of ``propagate`` folded in.

    Returns ``(psi1, ok)``; ``ok`` is False when an input is not finite, a depth is not > 0, ``dt`` is
    not > 0, the depth screen cannot clear the period, or the result leaves the domain: the caller then
    takes the checked array path, which names the cause. (The kernel's operations are those of
    :func:`estimators.exact.exact_flow_single` with the factors of each product and sum in the other
    order, which rounds alike: the same bits.)
    """
    n3 = psi.shape[0]
    out = np.empty((1, n3))
    v, w, p = qdot[0], qdot[1], qdot[2]
    if n3 == 0 or n3 % 3 != 0 or not (dt > 0.0 and math.isfinite(v + w + p + theta + dt)):
        return out[0], False
    flag = _flow_sample(0, v, w, p, theta, dt, psi.reshape(1, n3), Dx, Cx, Cy, f, out)
    return out[0], flag == 0


def exact_flow_compiled(psi, qdot, theta, dt, Dx, Cx, Cy, f) -> np.ndarray:
    """:func:`estimators.exact.exact_flow` (same arguments, same checks and errors), compiled."""
    # contiguous and writable, so that one compiled specialization serves every layout (a read-only
    # view would compile another, ~3 s, once per machine)
    psi, qdot, theta, dt = (np.require(x, np.float64, ("C", "W")) for x in (psi, qdot, theta, dt))
    B = psi.shape[0]
    out = np.empty_like(psi)
    flags = np.empty(B, dtype=np.uint8)
    loop = _loop_serial if B < SERIAL_BELOW else _loop_threads
    loop(psi, qdot, theta, dt, float(Dx), float(Cx), float(Cy), float(f), out, flags)
    if flags.any():
        if (flags & BAD_INPUT).any():
            check_psi_values(psi)  # the error propagate's own test would have raised
        suspect = np.flatnonzero(flags & SUSPECT)
        if suspect.size:
            check_depth_within_period(psi, qdot, theta, dt, Dx, Cx, Cy, f, suspect)
        if (flags & BAD).any():
            check_result(out, psi, qdot, theta, dt)
    return out


class ExactNumbaEstimator(ExactEstimator):
    """The exact flow of ``exact``, compiled by numba into one threaded loop; same bits as ``exact``.

    Its properties are ``exact``'s. One sample takes the compiled :func:`_flow_single` on the arrays as
    given (about 1.7 us, against ~6 us for ``exact``'s path on Python floats); a batch takes the threaded
    loop, which checks every result (finite, ``z > 0``) as it writes it, as ``exact_flow`` does per block.
    """

    name = "exact-numba"
    # the loop tests every entry of psi as it reads it (BAD_INPUT)
    _fast_path = FastPath(result_checked=True, inputs_checked=True, single_sample="raw")

    def _propagate_one(self, psi, qdot, theta, dt):
        if not single_sample_arrays(psi, qdot, theta, dt):
            return None  # another layout or type: the checked array path, compiled too
        g = self.geometry
        out, ok = _flow_single(psi, qdot, float(theta), float(dt), g.Dx, g.Cx, g.Cy, self.f)
        return out if ok else None

    def _propagate(self, psi, qdot, theta, dt):
        g = self.geometry
        return exact_flow_compiled(psi, qdot, theta, dt, g.Dx, g.Cx, g.Cy, self.f)

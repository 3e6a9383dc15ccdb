"""Input and result checks shared by the estimators (a private module of public names, scipy style).

Every check raises ``ValueError`` naming the parameter and the bad value, or
:class:`estimators.base.DepthCrossingError` for a point that crosses the
camera plane; none returns NaN.
"""

from __future__ import annotations

import math
import numbers
import re

import numpy as np

from robot.checks import number, reject_boolean
from robot.geometry import RobotGeometry


class DepthCrossingError(ValueError):
    """A point's depth reached 0 inside the period: it passed through the camera's plane.

    ``samples`` and ``points`` give the batch and point indices concerned.
    """

    def __init__(self, message: str, samples, points):
        super().__init__(message)
        self.samples = np.asarray(samples, dtype=int)
        self.points = np.asarray(points, dtype=int)

    def in_batch(self, offset: int) -> DepthCrossingError:
        """This error of a one-sample call as that of sample ``offset`` of a batch: ``samples`` and a message's
        ``(sample k)`` renumbered (for estimators that propagate a batch one sample at a time)."""
        message = re.sub(r"\(sample (\d+)\)", lambda m: f"(sample {int(m.group(1)) + offset})", str(self))
        return DepthCrossingError(message, self.samples + offset, self.points)


class EstimatorResultError(RuntimeError, ValueError):
    """An implementation's ``_propagate`` broke the interface: a result of the wrong shape, or a non-finite
    one from inputs whose true motion stays in front of the camera. The message names the class.

    A fault of the code, not of its inputs, hence a ``RuntimeError``; a ``ValueError`` too (as numpy's
    ``AxisError`` is an ``IndexError`` and a ``ValueError``), so that the command line's one error boundary
    and ``compare``'s per-run error rows report it in one line instead of a traceback.
    """


#: Below this magnitude (float64's max ** (1/4)) no product of four inputs overflows; eq. (4)'s terms are
#: at most cubic in psi, times a velocity. A non-finite result from such inputs is not an overflow.
NO_OVERFLOW_BELOW = float(np.finfo(float).max) ** 0.25


def row(a: np.ndarray, b: int) -> np.ndarray:
    return a if a.shape[0] == 1 else a[b : b + 1]


def scalar(name: str, value) -> float:
    reject_boolean(name, value)
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {name} = {value!r}") from None
    if not np.isfinite(out):
        raise ValueError(f"{name} must be finite, got {name} = {number(out)}")
    return out


def first_bad(name: str, arr: np.ndarray, bad: np.ndarray, rule: str) -> ValueError:
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    where = f"{name}[{', '.join(map(str, idx))}]" if idx else name
    return ValueError(f"{name} must be {rule}, got {where} = {number(arr[idx])}")


def check_covariance(name: str, M, size: int) -> np.ndarray:
    """``M`` as a float ``(size, size)`` covariance: finite, symmetric (to 1e-9 relative) and positive definite.

    Raises ``ValueError`` naming ``name``; positive definiteness by a Cholesky factorization, so a
    covariance that has lost it in a filter (or a user's noise matrix that never had it) stops here.
    """
    M = np.asarray(M, dtype=float)
    if M.shape != (size, size):
        raise ValueError(f"{name} must have shape ({size}, {size}), got shape {M.shape}")
    if not np.isfinite(M).all():
        raise ValueError(f"{name} must be finite")
    scale = float(np.max(np.abs(M))) if M.size else 0.0
    asym = float(np.max(np.abs(M - M.T))) if M.size else 0.0
    if asym > 1e-9 * scale:
        raise ValueError(f"{name} must be symmetric, got max |{name} - {name}^T| = {asym:.3g} (max |{name}| = {scale:.3g})")
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        eig = float(np.linalg.eigvalsh(0.5 * (M + M.T)).min())
        raise ValueError(f"{name} must be positive definite, got smallest eigenvalue {eig:.3g}") from None
    return M


def in_domain(psi: np.ndarray) -> bool:
    """Whether every sample of ``psi`` ``(B, 3n)`` is finite with every depth ``> 0``.

    One reduction each and no temporaries: a non-finite entry makes the sum non-finite and a NaN
    depth fails the minimum. A finite sum that overflows (or ``inf - inf``) only answers ``False``,
    so a caller's exact check, which names the entry, decides.
    """
    n = psi.shape[1] // 3
    with np.errstate(over="ignore", invalid="ignore"):
        return bool(np.isfinite(psi.sum()) and psi[:, 2 * n :].min() > 0)


def real_array(name: str, value) -> np.ndarray:
    """``value`` as a float array if it holds real numbers only, else a ``ValueError`` naming ``name``.

    ``np.asarray(value, dtype=float)`` alone would read ``"0.2"`` as 0.2, a complex number's real part
    (with a warning), ``True`` in an object array as 1.0, and raise numpy's ``TypeError`` for ``None``,
    a set or a dict: each is refused here instead.
    """
    reject_boolean(name, value)
    try:
        arr = np.asarray(value)
        bad = [x for x in arr.reshape(-1) if not isinstance(x, numbers.Real) or isinstance(x, _BOOLS)][:1] \
            if arr.dtype.kind == "O" else []
        if arr.dtype.kind in "fiu" or (arr.dtype.kind == "O" and not bad):
            return arr.astype(float, copy=False)  # object arrays: Decimal, Fraction, numpy scalars, Python numbers
    except (TypeError, ValueError, OverflowError) as exc:  # ragged nested lists; an int beyond float's range
        raise ValueError(f"{name} must be real numbers: {exc}") from None
    if bad:
        raise ValueError(f"{name} must be real numbers, got {bad[0]!r} in {name}")
    what = {"c": "complex numbers", "U": "strings", "S": "bytes", "b": "booleans"}.get(arr.dtype.kind, f"dtype {arr.dtype}")
    raise ValueError(f"{name} must be real numbers, got {what}")


def check_inputs(psi, qdot, theta, dt, psi_values: bool = True):
    """Validate and normalize the arguments of ``propagate``.

    Returns ``psi (B, 3n)``, ``qdot (B|1, 3)``, ``theta (B|1,)``, ``dt (B|1,)`` and
    whether ``psi`` was a single sample. ``psi_values=False`` leaves out the finite / ``z > 0``
    test of ``psi``'s entries (its two passes over a big batch) for a caller that makes it as it
    reads them, and calls :func:`check_psi_values` on what it flags.
    """
    psi = real_array("psi", psi)
    if psi.ndim not in (1, 2) or psi.shape[-1] == 0 or psi.shape[-1] % 3:
        raise ValueError(f"psi must have shape (3n,) or (B, 3n) with n >= 1, got shape {psi.shape}")
    single = psi.ndim == 1
    psi2 = psi[None] if single else psi
    B = psi2.shape[0]
    if B == 0:
        raise ValueError("psi must hold at least one sample, got shape (0, 3n)")
    if psi_values and not in_domain(psi2):
        check_psi_values(psi)
    try:
        qdot2, theta2, dt2 = _check_motion(qdot, theta, dt, B, single)
    except ValueError:
        if not psi_values:
            check_psi_values(psi)  # a bad psi is reported first, as when its test runs above
        raise
    return psi2, qdot2, theta2, dt2, single


def _check_motion(qdot, theta, dt, B: int, single: bool):
    """``qdot (B|1, 3)``, ``theta (B|1,)`` and ``dt (B|1,)`` of :func:`check_inputs`, checked."""
    qdot = real_array("qdot", qdot)
    if qdot.shape == (3,):
        qdot2 = qdot[None]
    elif qdot.ndim == 2 and qdot.shape[1] == 3 and qdot.shape[0] in (1, B) and not single:
        qdot2 = qdot
    else:
        want = "(3,)" if single else f"(3,) or ({B}, 3)"
        raise ValueError(f"qdot must have shape {want}, got shape {qdot.shape}")
    if not np.isfinite(qdot2).all():
        raise first_bad("qdot", qdot, ~np.isfinite(qdot), "finite")

    theta2 = per_sample("theta", theta, B, single)
    dt2 = per_sample("dt", dt, B, single)
    if not (dt2 > 0).all():
        raise first_bad("dt", np.asarray(dt, dtype=float), ~(np.asarray(dt, dtype=float) > 0), "> 0 seconds")
    return qdot2, theta2, dt2


def check_psi_values(psi: np.ndarray) -> None:
    """Raise the ``ValueError`` naming the first non-finite entry of ``psi`` (``(3n,)`` or ``(B, 3n)``), or
    else its first depth that is not ``> 0``; return if there is none."""
    if not np.isfinite(psi).all():
        raise first_bad("psi", psi, ~np.isfinite(psi), "finite")
    psi2 = psi[None] if psi.ndim == 1 else psi
    z = psi2[:, 2 * (psi2.shape[1] // 3) :]
    if not (z > 0).all():
        b, i = np.argwhere(~(z > 0))[0]
        where = f"z[{i}]" if psi.ndim == 1 else f"z[{b}, {i}]"
        raise ValueError(f"depth z must be > 0 (a point at or behind the camera), got {where} = {number(z[b, i])}")


def per_sample(name: str, value, B: int, single: bool) -> np.ndarray:
    arr = real_array(name, value)
    if arr.ndim == 0:
        out = arr.reshape(1)
    elif arr.ndim == 1 and arr.shape[0] in (1, B) and not single:
        out = arr
    else:
        want = "a scalar" if single else f"a scalar or shape ({B},)"
        raise ValueError(f"{name} must be {want}, got shape {arr.shape}")
    if not np.isfinite(out).all():
        raise first_bad(name, arr, ~np.isfinite(arr), "finite")
    return out


_BOOLS = (bool, np.bool_)


def screen_single_sample(psi, qdot, theta, dt):
    """Cheap acceptance test for one well-formed sample, as Python floats ``(psi, qdot, theta, dt)``, else ``None``.

    ``None`` does not mean the input is bad: the caller then runs
    :func:`check_inputs`, which either raises the precise error or accepts
    (a finite input whose sum overflows, say).
    """
    if type(psi) is not np.ndarray or psi.ndim != 1 or psi.dtype != np.float64:
        return None
    lst = psi.tolist()
    n3 = len(lst)
    if n3 == 0 or n3 % 3:
        return None
    if type(qdot) is np.ndarray and qdot.dtype == np.float64 and qdot.shape == (3,) and isinstance(theta, float) and isinstance(dt, float):
        q = qdot.tolist()  # the closed loop's case: no conversion to try (a float array's entries are floats)
        theta, dt = float(theta), float(dt)  # numpy.float64 would carry numpy scalars into the caller's map
    else:
        # Anything but real numbers (a boolean, a string, None, a set) goes to the full check, which names it.
        theta, dt = _real(theta), _real(dt)
        if type(qdot) is np.ndarray:
            q = [float(x) for x in qdot.tolist()] if qdot.ndim == 1 and qdot.dtype.kind in "fiu" else []
        else:
            q = [_real(x) for x in qdot] if type(qdot) in (list, tuple) else []
        if theta is None or dt is None or len(q) != 3 or None in q:
            return None
    # NaN and inf survive a sum; an overflow to inf only sends us to the full check.
    if not (math.isfinite(sum(lst) + sum(q) + theta + dt) and dt > 0 and min(lst[2 * n3 // 3 :]) > 0):
        return None
    return lst, q, theta, dt


def _real(x) -> float | None:
    """``x`` as a float if it is one real number (Python's or numpy's, a 0-d array too; not a boolean), else ``None``."""
    if isinstance(x, (float, int, np.floating, np.integer)) and not isinstance(x, _BOOLS):
        return float(x)
    if type(x) is np.ndarray and x.ndim == 0 and x.dtype.kind in "fiu":
        return float(x)
    return None


def single_sample_arrays(psi, qdot, theta, dt) -> bool:
    """Whether one sample has the types a compiled single-sample path takes as they are.

    ``psi`` ``(3n,)`` and ``qdot`` ``(3,)`` C-contiguous, writable float64 arrays, ``theta`` and ``dt``
    floats (``numpy.float64`` included, booleans not). Values are not looked at: the compiled path checks them.
    """
    return (
        type(psi) is np.ndarray and psi.ndim == 1 and psi.dtype == np.float64 and psi.flags.c_contiguous
        and psi.flags.writeable  # a compiled signature for writable arrays does not take read-only ones
        and type(qdot) is np.ndarray and qdot.shape == (3,) and qdot.dtype == np.float64 and qdot.flags.c_contiguous
        and qdot.flags.writeable
        and isinstance(theta, float) and isinstance(dt, float)
    )


def raise_if_depth_crossing(psi, qdot, theta, dt, geometry: RobotGeometry, f: float, cause: Exception) -> None:
    """After a solver failure: if the true depth of some point reaches 0 within the period, report that.

    Integrators of eq. (4) blow up as ``z -> 0`` (``X``, ``Y`` grow like ``1/z``)
    and fail with their own messages; the geometric ground truth, sampled at
    65 instants, tells whether that is the cause. Otherwise ``cause`` is re-raised.
    """
    from robot.landmark import geometric_depths

    for b in range(psi.shape[0]):
        T = float(row(dt, b)[0])
        depths = geometric_depths(psi[b], row(qdot, b)[0], float(row(theta, b)[0]), np.linspace(0.0, T, 65), geometry, f)
        if (depths <= 0).any():
            points = np.nonzero((depths <= 0).any(axis=0))[0]
            raise DepthCrossingError(
                f"depth of point {int(points[0])} (sample {b}) reaches 0 within the period (dt = {number(T)} s): "
                f"the point crosses the camera plane (the integrator failed: {str(cause).splitlines()[0][:120]})",
                np.full(points.size, b),
                points,
            ) from cause
    raise cause


def raise_if_implementation_fault(out: np.ndarray, psi, qdot, theta, dt, geometry: RobotGeometry, f: float,
                                  who: str) -> None:
    """Raise :class:`EstimatorResultError` naming ``who`` (``"Class._propagate"``) if ``out`` has a non-finite entry that neither a depth
    crossing nor an overflow explains: the inputs of its sample are below :data:`NO_OVERFLOW_BELOW` and their
    true depths, sampled at 65 instants of the period, stay finite and > 0. Otherwise return, and
    :func:`check_result` names the cause (a NaN from a plugin was reported as "depth ... reached 0").
    """
    bad = ~np.isfinite(out)
    if not bad.any():
        return
    b, j = (int(i) for i in np.argwhere(bad)[0])
    q, th, T = row(qdot, b)[0], float(row(theta, b)[0]), float(row(dt, b)[0])
    if max(float(np.abs(psi[b]).max()), float(np.abs(q).max()), abs(th), T) >= NO_OVERFLOW_BELOW:
        return
    from robot.landmark import geometric_depths

    with np.errstate(all="ignore"):
        depths = geometric_depths(psi[b], q, th, np.linspace(0.0, T, 65), geometry, f)
    if not (np.isfinite(depths).all() and (depths > 0).all()):
        return
    raise EstimatorResultError(
        f"{who} returned a non-finite result, psi[{j}] = {number(out[b, j])} (sample {b}), from finite "
        f"inputs whose true depths stay > 0 over the period (dt = {number(T)} s, min depth {number(depths.min(), 3)} m):"
        " a fault of the implementation, not a depth crossing"
    )


def check_result(out: np.ndarray, psi, qdot, theta, dt) -> None:
    """Report a propagation that left the domain instead of returning NaN, inf or ``z <= 0``."""
    if in_domain(out):
        return
    n = out.shape[1] // 3
    z = out[:, 2 * n :]
    finite = np.isfinite(out)
    if finite.all() and (z > 0).all():  # only the one-pass test's sum overflowed
        return
    if (z > 0).all() and np.isfinite(z).all():
        b, j = (int(i) for i in np.argwhere(~finite)[0])
        raise ValueError(f"the propagation overflowed: sample {b} gives psi[{j}] = {number(out[b, j])} from "
                         f"psi[{j}] = {number(psi[b, j])} (inputs too large for float64)")
    bad_z = ~(z > 0) | ~finite[:, 2 * n :] | ~finite[:, : 2 * n].reshape(-1, n, 2).all(axis=2)
    samples, points = np.nonzero(bad_z)
    b, i = int(samples[0]), int(points[0])
    raise DepthCrossingError(
        f"depth of point {i} (sample {b}) reached 0 within the period (dt = {number(row(dt, b)[0])} s, "
        f"z_k = {number(psi[b, 2 * n + i])}): the point crossed the camera plane and has no projection",
        samples,
        points,
    )


def triple(name: str, value) -> np.ndarray:
    """``value`` as 3 finite values >= 0 (a velocity noise for ``(v, omega, varpi)``)."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.isfinite(arr).all() or (arr < 0).any():
        raise ValueError(f"{name} must be 3 finite values >= 0 (v, omega, varpi), got {name} = {value!r}")
    return arr


def positive(name: str, value, allow_zero: bool = False) -> float:
    """``value`` as a finite number > 0 (or >= 0 with ``allow_zero``)."""
    out = scalar(name, value)
    if not (out >= 0 if allow_zero else out > 0):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {name} = {number(value)}")
    return out

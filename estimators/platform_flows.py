"""Propagation of any feature through image loss on any platform: the flow of ``psi = (s, depth)``.

With the platform's input ``u`` held over ``[t_k, t_k + dt]``, its configuration follows
``q(t) = advance(q_k, u, t)`` and the camera's twist ``nu(t) = camera_twist(u, q(t))`` (the role of
``J_r(theta(t))`` in eq. (5)); the state then obeys

    d psi / dt = ( L(s, depth) nu(t),  depth-rule(s, depth, nu(t)) )

(:meth:`robot.features.Feature.psi_dot`), which for the cart with a pan camera and points is
eq. (4)-(5) itself. Explicit Runge-Kutta schemes integrate it for every (platform, feature) pair.

Closed forms
------------
The scene is static, so the features at the end of the period depend only on the camera's
displacement over it, ``P -> R P + p`` for a fixed point's camera coordinates, not on the path. A
platform that gives that displacement exactly (:meth:`robot.platforms.Platform.camera_motion`) has an
exact flow for points and lines (:func:`rigid_flow`): points move as ``P -> R P + p``; a line's plane
moves rigidly, and the new image line is the trace of the moved 3-D line, whose interpretation plane is
the combination of the moved interpretation plane and the moved plane that passes through the camera
centre.

- ``cart-pan`` with ``points``: eq. (6) (:mod:`estimators.exact`), the paper's; with ``lines``: the
  unicycle arc and the pan rotation (:func:`robot.platforms.cart.cart_camera_motion`).
- ``free-camera`` and ``cart-fixed``: the twist is constant over the period, so the camera makes a screw
  motion, the SE(3) exponential (:mod:`robot.platforms.rigid_motion`); ``cart-fixed`` also by its arc.
- An arm: its twist changes with ``q`` within the period, but the joints end it exactly at
  ``q + qdot dt``, so forward kinematics gives the displacement exactly.
- A platform that gives only its twist (a plugin without ``_camera_motion``), or another feature: no
  closed form; a Runge-Kutta scheme with sub-steps, or ``scipy``, is the reference.

The closed forms check the depths at the end of the period only (eq. (6)'s estimator checks within it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from estimators.base import DepthCrossingError, Estimator, EstimatorState, Measurement
from robot import features as feature_kinds
from robot import platforms as platform_kinds
from robot.features import Feature, Lines, Points, interpretation_normal, line_of_normal
from robot.platforms import CartPan, Platform
from robot.platforms.rigid_motion import point_motion, transform_plane


@dataclass(frozen=True)
class Tableau:
    """An explicit Runge-Kutta method: Butcher's ``a`` (lower triangle), weights ``b``, nodes ``c``, and its order."""

    name: str
    order: int
    a: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]
    c: tuple[float, ...]


EULER = Tableau("euler", 1, ((0.0,),), (1.0,), (0.0,))
RK4 = Tableau("rk4", 4, ((0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0)),
              (1 / 6, 1 / 3, 1 / 3, 1 / 6), (0.0, 0.5, 0.5, 1.0))
TABLEAUS = {t.name: t for t in (EULER, RK4)}
#: What :class:`PlatformEstimator` takes as ``method``: the tableaux, the scipy reference and the closed form.
METHODS = (*TABLEAUS, "scipy", "exact")


def state_derivative(platform: Platform, feature: Feature, psi, u, q_k, t, f: float = 1.0) -> np.ndarray:
    """``d psi / dt`` at ``t`` seconds into the period (module docstring), batched: ``psi`` ``(B, m)``,
    ``u`` ``(B, k)``, ``q_k`` ``(B, c)``, ``t`` ``(B,)``."""
    twist = platform.camera_twist(u, platform.advance(q_k, u, t))
    return feature.psi_dot(psi, twist, f)


def runge_kutta_flow(platform: Platform, feature: Feature, psi, u, q_k, dt, tableau: Tableau = RK4,
                     substeps: int = 1, f: float = 1.0) -> np.ndarray:
    """``psi`` after ``dt`` (``(B,)``) by ``substeps`` steps of ``tableau`` on :func:`state_derivative`."""
    h = np.asarray(dt, dtype=float) / substeps
    hh = h[:, None]
    t = np.zeros_like(h)
    for _ in range(substeps):
        stages = []
        for i in range(len(tableau.b)):
            y = psi
            for j in range(i):
                if tableau.a[i][j]:
                    y = y + hh * (tableau.a[i][j] * stages[j])
            stages.append(state_derivative(platform, feature, y, u, q_k, t + tableau.c[i] * h, f))
        psi = psi + hh * sum(bi * k for bi, k in zip(tableau.b, stages) if bi)
        t = t + h
    return psi


def rigid_flow(feature: Feature, psi, R, p, f: float = 1.0) -> np.ndarray:
    """Exact ``psi`` after the camera's displacement, the point map ``P -> R P + p`` (``(B, 3, 3)``, ``(B, 3)``),
    for points or for lines and their planes (module docstring)."""
    s, depth = feature.split(psi)
    if isinstance(feature, Points):
        P = Points.to_camera_points(s, depth, f)
        P = np.einsum("bij,bnj->bni", R, P) + p[:, None, :]
        return feature.join(*Points.from_camera_points(P, f))
    if isinstance(feature, Lines):
        R, p = R[:, None], p[:, None]
        n, d = transform_plane(depth[..., :3], depth[..., 3], R, p)
        m_I, d_I = transform_plane(interpretation_normal(s, f), 0.0, R, p)
        # the plane through the new camera centre that holds the moved line: d n_I' - d_I' n'
        m = d[..., None] * m_I - d_I[..., None] * n
        lines = line_of_normal(m, f, near=s[..., 1])
        return feature.join(lines, np.concatenate([n, d[..., None]], axis=-1))
    raise ValueError(f"no rigid-motion flow for features {feature.name!r}; it has one for points and lines")


def screw_flow(feature: Feature, psi, twist, dt, f: float = 1.0) -> np.ndarray:
    """Exact ``psi`` after ``dt`` (``(B,)``) at the constant camera twist ``(B, 6)``: :func:`rigid_flow` of the
    SE(3) exponential."""
    return rigid_flow(feature, psi, *point_motion(twist, dt), f)


def scipy_flow(platform: Platform, feature: Feature, psi, u, q_k, dt, f: float = 1.0, rtol: float = 1e-12,
               atol: float = 1e-12) -> np.ndarray:
    """``psi`` after ``dt`` by ``scipy.integrate.solve_ivp`` (DOP853) on :func:`state_derivative`, one call per
    sample: the independent numerical reference for pairs without a closed form (an arm)."""
    from scipy.integrate import solve_ivp

    out = np.empty_like(psi)
    for b in range(psi.shape[0]):
        ub, qb = u[b : b + 1], q_k[b : b + 1]

        def rhs(t, y):
            return state_derivative(platform, feature, y[None], ub, qb, np.array([t]), f)[0]

        sol = solve_ivp(rhs, (0.0, float(dt[b])), psi[b], method="DOP853", rtol=rtol, atol=atol)
        out[b] = sol.y[:, -1] if sol.success else np.nan  # a failed solve (a depth through 0) is reported as such
    return out


def closed_form_kind(platform, feature) -> str | None:
    """Which closed form the pair has: ``"eq6"`` (the cart with a pan camera and points: the paper's), ``"rigid"``
    (a platform that gives its camera's exact displacement, with points or lines) or ``None``. ``platform`` may
    be a platform or its class (so that an arm's pair is answered without building the arm)."""
    kind = platform if isinstance(platform, type) else type(platform)
    feature = feature if isinstance(feature, type) else type(feature)
    if issubclass(kind, CartPan) and issubclass(feature, Points):
        return "eq6"
    if kind.has_camera_motion_defined() and issubclass(feature, (Points, Lines)):
        return "rigid"
    return None


def closed_form(platform: Platform, feature: Feature, f: float = 1.0) -> Callable | None:
    """The exact one-period map ``(psi, u, q, dt) -> psi`` of the pair (batched, checked arrays), or ``None``."""
    kind = closed_form_kind(platform, feature)
    if kind == "eq6":
        from estimators.exact import ExactEstimator

        exact = ExactEstimator(platform.geometry, f=f)

        def cart_flow(psi, u, q, dt):
            """Eq. (6) through :class:`estimators.exact.ExactEstimator`."""
            return exact.propagate(psi, u, q[:, 0], dt)

        return cart_flow
    if kind == "rigid":

        def rigid_motion_flow(psi, u, q, dt):
            """The features moved by the camera's exact displacement over the period."""
            return rigid_flow(feature, psi, *platform.camera_motion(u, q, dt), f)

        return rigid_motion_flow
    return None


def has_closed_form(platform, features) -> bool:
    """Whether the pair (names, classes or instances) has a closed form; a name is answered from its class."""
    if isinstance(platform, str):
        platform = platform_kinds.get(platform)
    if not isinstance(platform, type) and callable(platform) and not hasattr(platform, "camera_twist"):
        platform = platform()  # a plain factory function: build it to learn its class
    return closed_form_kind(platform, feature_kinds.get(features)) is not None


def _as_rows(name: str, value, size: int, B: int) -> np.ndarray:
    """``value`` as ``(B, size)`` (given as ``(size,)``, ``(1, size)`` or ``(B, size)``), or a ``ValueError`` naming it."""
    arr = np.asarray(() if value is None and size == 0 else value, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != size or arr.shape[0] not in (1, B):
        raise ValueError(f"{name} must have shape ({size},) or ({B}, {size}), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} must be finite, got {name}[{', '.join(map(str, bad))}] = {arr[tuple(bad)]}")
    return np.broadcast_to(arr, (B, size))


class PlatformEstimator:
    """Reconstruction of any feature on any platform through image loss: ``propagate(psi, u, q, dt)``, batched.

    The interface of :class:`estimators.base.Estimator` with the platform's input ``u`` and
    configuration ``q`` in place of ``(qdot, theta)``: ``psi`` ``(m,)`` or ``(B, m)`` in the layout of
    :mod:`robot.features.base`, ``u`` ``(k,)`` or ``(B, k)``, ``q`` ``(c,)`` or ``(B, c)`` (``None`` for a
    platform without configuration), ``dt`` > 0 scalar or ``(B,)``; ``propagate`` is pure. ``method`` is
    ``"euler"``, ``"rk4"`` (``substeps`` steps per period), ``"scipy"`` (adaptive DOP853 at 1e-12, the
    reference where no closed form exists) or ``"exact"`` (where :func:`closed_form` has one). The
    stateful layer (``reset``, ``predict``, ``update`` on :class:`estimators.EstimatorState`) is that of
    :class:`estimators.Estimator`, with the depth-like state in place of ``z``. For ``cart-pan`` with points, ``propagate(psi, qdot, (theta,), dt)`` is eq. (5) as the
    built-in estimators compute it.

    How it plugs in: ``estimators.create(name, platform=..., features=...)`` builds this class for a
    platform or a feature other than the paper's (the name choosing ``method``), and its
    :meth:`properties` carry the keys of :meth:`estimators.Estimator.properties` plus ``platform`` and
    ``features``.
    """

    def __init__(self, platform="cart-pan", features="points", *, method: str = "rk4", substeps: int = 1,
                 f: float = 1.0):
        self.platform = platform_kinds.create(platform)
        self.features = feature_kinds.get(features)
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got method = {method!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got substeps = {substeps!r}")
        if isinstance(f, bool) or not isinstance(f, (int, float, np.floating, np.integer)) or not np.isfinite(f) or f <= 0:
            raise ValueError(f"f must be a finite number > 0, got f = {f!r}")
        self.method, self.substeps, self.f = method, int(substeps), float(f)
        self._exact = closed_form(self.platform, self.features, self.f) if method == "exact" else None
        if method == "exact" and self._exact is None:
            raise ValueError(f"method 'exact': no closed form is known for platform {self.platform.name!r} with "
                             f"features {self.features.name!r}; use method 'rk4' with substeps")

    def __repr__(self) -> str:
        return (f"PlatformEstimator(platform={self.platform.name!r}, features={self.features.name!r}, "
                f"method={self.method!r}, substeps={self.substeps}, f={self.f})")

    def properties(self) -> dict[str, object]:
        """:meth:`estimators.Estimator.properties` (its defaults where this class declares nothing), with ``platform``
        and ``features``."""
        exact = self.method == "exact"
        order = TABLEAUS[self.method].order if self.method in TABLEAUS else None
        return {**Estimator.properties(), "name": self.method, "order": order,
                "exact": exact, "batched": True, "platform": self.platform.name, "features": self.features.name}

    def propagate(self, psi, u, q, dt) -> np.ndarray:
        """``psi`` at ``t_k + dt`` with ``u`` held from the configuration ``q`` (class docstring); a depth that
        reaches 0 raises :class:`estimators.DepthCrossingError`."""
        psi_arr = np.asarray(psi, dtype=float)
        single = psi_arr.ndim == 1
        psi2 = psi_arr[None, :] if single else psi_arr
        if psi2.ndim != 2:
            raise ValueError(f"psi must have shape (m,) or (B, m), got shape {psi_arr.shape}")
        B = psi2.shape[0]
        s, depth = self.features.split(psi2)
        self.features.check_depth(depth)
        u2 = _as_rows("u", u, len(self.platform.inputs), B)
        q2 = _as_rows("q", q, len(self.platform.configuration), B)
        dt2 = np.broadcast_to(np.asarray(dt, dtype=float), (B,)) if np.ndim(dt) <= 1 and np.size(dt) in (1, B) else None
        if dt2 is None or not (np.isfinite(dt2) & (dt2 > 0)).all():
            raise ValueError(f"dt must be finite and > 0, a scalar or of shape ({B},), got dt = {dt!r}")
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if self._exact is not None:
                out = np.asarray(self._exact(psi2, u2, q2, dt2), dtype=float)
            elif self.method == "scipy":
                out = scipy_flow(self.platform, self.features, psi2, u2, q2, dt2, self.f)
            else:
                out = runge_kutta_flow(self.platform, self.features, psi2, u2, q2, dt2, TABLEAUS[self.method],
                                       self.substeps, self.f)
        self._check_result(out)
        return out[0] if single else out

    def reset(self, measurement: Measurement, depth=None) -> EstimatorState:
        """State from a full measurement and the depth-like state (``depth`` overrides ``measurement.z``):
        depths for points, the planes ``(a, b, c, d)`` one after the other for lines."""
        depth = measurement.z if depth is None else depth
        if depth is None:
            raise ValueError(f"depth is required to reset an estimator of {self.features.name}: the camera does not "
                             f"measure {', '.join(self.features.depth_names)}")
        psi = np.concatenate([np.asarray(measurement.s, dtype=float).ravel(), np.asarray(depth, dtype=float).ravel()])
        self.features.check_depth(self.features.split(psi)[1])
        return EstimatorState(psi=psi)

    def predict(self, state: EstimatorState, u, q, dt) -> EstimatorState:
        """State at ``t_k + dt`` (the image is lost): propagation of the mean."""
        return state.replace(psi=self.propagate(state.psi, u, q, dt))

    def update(self, state: EstimatorState, measurement: Measurement) -> EstimatorState:
        """Visible features take the measured ``s`` (and depth-like state, if given), as the paper does while
        the image is available."""
        s, depth = self.features.split(state.psi)
        n = s.shape[0]
        visible = np.ones(n, dtype=bool) if measurement.visible is None else np.asarray(measurement.visible, dtype=bool)
        if visible.shape != (n,):
            raise ValueError(f"visible must have shape ({n},), got shape {visible.shape}")
        s, depth = s.copy(), depth.copy()
        s[visible] = np.asarray(measurement.s, dtype=float).reshape(s.shape)[visible]
        if measurement.z is not None:
            depth[visible] = np.asarray(measurement.z, dtype=float).reshape(depth.shape)[visible]
        return state.replace(psi=self.features.join(s, depth))

    def _check_result(self, out: np.ndarray) -> None:
        n = self.features.count(out)
        ok = np.isfinite(out).reshape(out.shape[0], -1).all(axis=1)
        if isinstance(self.features, Points):
            ok &= (out[:, 2 * n :] > 0).all(axis=1)
        if not ok.all():
            samples = np.flatnonzero(~ok)
            points = np.flatnonzero(~((out[samples, 2 * n :] > 0) if isinstance(self.features, Points)
                                      else np.isfinite(out[samples, 2 * n :])).all(axis=0))
            raise DepthCrossingError(f"a feature's depth left its domain within the period (sample {int(samples[0])}): "
                                     f"it passed through the camera's plane", samples, points % n)

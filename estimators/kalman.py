r"""Kalman filters over any registered flow: the mechanics that ``ekf`` and ``ukf`` share.

A :class:`KalmanFilter` is composed, not inherited: a *flow* (any estimator, by registered name or as
an instance: ``exact`` for ``ekf`` and ``ukf``, ``rk4`` for ``ekf-rk4``) carries the mean, a
:class:`~estimators.noise.FilterNoise` the noise model. The state is the paper's
``psi = [X1, Y1, ..., Xn, Yn, z1, ..., zn]`` with its covariance ``P``, carried in
:class:`~estimators.base.EstimatorState`; the filter's own record between calls is a
:class:`FilterMemory`. :mod:`estimators.ekf` and :mod:`estimators.ukf` fill ``predict`` and ``update``
with filterpy's filters; ``docs/filters.md`` gives the derivations and the measurements behind each
choice. Model (eq. (5) and eq. (6) corrected)::

    psi_{k+1} = Phi(psi_k, qdot_k, theta_k, T)          the flow
    P_{k+1}   = F P_k F' + Q                             F = d Phi / d psi
    Q = G (Sigma_q + Sigma_m + Sigma_d) G' + sigma_T^2 g_T g_T'

``F``, ``G = d Phi / d qdot`` and ``g_T = d Phi / d T`` are the flow's own (``state_jacobian`` and
``input_jacobians``: analytic for ``exact``) when it provides them, else central differences of its
``propagate`` (:mod:`estimators.jacobians`).

Parametrization: the filter carries inverse depths ``1/z`` (``"inverse-depth"``, the default;
``"depth"`` keeps ``z``). The predicted covariance is the same in either coordinate; the update,
linear in the filter's coordinates, is not: the features' motion is nearly affine in ``1/z``, so a
correction from a wrong depth guess lands near the depth the features imply instead of overshooting.
The interface's ``psi`` and ``cov`` stay in ``z``.

Measurement: the visible points' features (``R`` from the noise model, or ``Measurement.R``) and, when
given, their depths (``depth_std``). A partly occluded landmark updates only its visible points; a
total loss only predicts. After an update each depth is kept in ``[min_depth, max_depth]``; every call
refuses a ``cov`` or ``R`` that is not symmetric positive definite. ``update`` leaves the normalized
innovation squared in ``FilterMemory.nis`` for consistency checks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag

from estimators._checks import check_covariance, check_inputs, positive
from estimators.base import Estimator, EstimatorState, FastPath, Measurement
from estimators.jacobians import central_input_jacobians, central_state_jacobian
from estimators.noise import DELAY_BASELINE_STEPS, FilterNoise

#: How the filter carries depth internally (module docstring, "Parametrization").
PARAMETRIZATIONS = ("inverse-depth", "depth")
_NOISE_OPTIONS = tuple(f.name for f in dataclasses.fields(FilterNoise))


class KalmanFilter(Estimator):
    """A Kalman filter's shared mechanics over a flow and a noise model (module docstring).

    Options (all keyword): ``flow``: the estimator that carries the mean, a registered name or an
    instance (default the class's ``flow``); ``noise``: a :class:`~estimators.noise.FilterNoise`, and
    any of its fields as keywords (``velocity_noise_std=...``), which replace that field; ``min_depth``,
    ``max_depth``: bounds on a depth after an update, m; ``parametrization``: ``"inverse-depth"``
    (default) or ``"depth"``. Subclasses implement :meth:`predict` and :meth:`update`.
    """

    order = None
    exact = False  # a filter's mean is its flow's (Capabilities.flow), its covariance an approximation
    batched = True
    provides_covariance = True
    #: Given no depths (``depth = "ekf"`` in a scenario) it learns them from the features, from ``depth_guess``.
    learns_depth = True
    flow = "exact"
    # propagate is the flow's own, its checks included (the flow's propagate reports every bad input)
    _fast_path = FastPath(result_checked=True, inputs_checked=True, single_sample="raw")

    def __init__(self, geometry=None, *, Dx=None, Cx=None, Cy=None, f: float = 1.0, flow=None,
                 noise: FilterNoise | None = None, min_depth: float = 1e-2, max_depth: float = 1e3,
                 parametrization: str = "inverse-depth", **noise_options):
        super().__init__(geometry, Dx=Dx, Cx=Cx, Cy=Cy, f=f)
        self.flow_estimator = self._build_flow(self.flow if flow is None else flow)
        if noise is not None and not isinstance(noise, FilterNoise):
            raise ValueError(f"noise must be an estimators.noise.FilterNoise, got noise = {noise!r}")
        if set(noise_options) - set(_NOISE_OPTIONS):
            raise TypeError(f"{type(self).__name__}() got unexpected keyword argument(s) "
                            f"{', '.join(map(repr, sorted(set(noise_options) - set(_NOISE_OPTIONS))))}")
        noise = FilterNoise(**noise_options) if noise is None else noise.replace(**noise_options)
        self.noise = noise.for_focal(self.f)
        self.min_depth = positive("min_depth", min_depth)
        self.max_depth = positive("max_depth", max_depth)
        if not self.max_depth > self.min_depth:
            raise ValueError(f"max_depth must be > min_depth = {self.min_depth}, got max_depth = {max_depth!r}")
        if parametrization not in PARAMETRIZATIONS:
            raise ValueError(f"parametrization must be one of {PARAMETRIZATIONS}, got parametrization = {parametrization!r}")
        self.parametrization = parametrization

    def _build_flow(self, flow) -> Estimator:
        """The flow estimator, built with this filter's geometry and ``f`` (an instance is taken as is, and must
        share them); a flow that is itself a filter is refused."""
        from estimators.registry import create

        if isinstance(flow, str):
            built = create(flow, geometry=self.geometry, f=self.f)
            self.flow = flow
        elif hasattr(flow, "propagate"):
            built = flow
            if getattr(built, "geometry", self.geometry) != self.geometry or getattr(built, "f", self.f) != self.f:
                raise ValueError(f"flow {built!r} has another geometry or f than the filter: build it with the same")
            self.flow = getattr(built, "name", "") or type(built).__name__
        else:
            raise ValueError(f"flow must be a registered estimator name or an estimator, got flow = {flow!r}")
        if getattr(built, "provides_covariance", False):
            raise ValueError(f"flow must be a flow, not a filter, got flow = {self.flow!r}")
        return built

    def __repr__(self) -> str:
        g, nz = self.geometry, self.noise
        return (f"{type(self).__name__}(Dx={g.Dx}, Cx={g.Cx}, Cy={g.Cy}, f={self.f}, flow={self.flow!r}, "
                f"velocity_noise_std={nz.velocity_noise_std.tolist()}, model_velocity_std={nz.model_velocity_std.tolist()}, "
                f"period_jitter_std={nz.period_jitter_std}, feature_noise_px={nz.feature_noise_px}, "
                f"depth_std={nz.depth_std}, depth_guess={nz.depth_guess}, depth_guess_std={nz.depth_guess_std}, "
                f"parametrization={self.parametrization!r})")

    # -- the mean: the flow's -----------------------------------------------------------
    def _propagate_one(self, psi, qdot, theta, dt):
        return self.flow_estimator.propagate(psi, qdot, theta, dt)

    def _propagate(self, psi, qdot, theta, dt):
        return self.flow_estimator.propagate(psi, qdot, theta, dt)

    # -- model -------------------------------------------------------------------------
    @property
    def feature_std(self) -> float:
        """Feature noise in units of ``f``."""
        return self.noise.feature_std

    def state_jacobian(self, psi, qdot, theta, dt) -> np.ndarray:
        """``F = d Phi / d psi`` ``(3n, 3n)``: the flow's own if it has one, else central differences."""
        own = getattr(self.flow_estimator, "state_jacobian", None)
        if own is not None:
            return own(psi, qdot, theta, dt)
        return central_state_jacobian(self.flow_estimator.propagate, psi, qdot, theta, dt)

    def input_jacobians(self, psi, qdot, theta, dt) -> tuple[np.ndarray, np.ndarray]:
        """``G = d Phi / d qdot`` ``(3n, 3)`` and ``g_T = d Phi / d T`` ``(3n,)``: the flow's own, else central differences."""
        own = getattr(self.flow_estimator, "input_jacobians", None)
        if own is not None:
            return own(psi, qdot, theta, dt)
        return central_input_jacobians(self.flow_estimator.propagate, psi, qdot, theta, dt)

    def depth_process_noise(self, psi) -> np.ndarray:
        """:meth:`estimators.noise.FilterNoise.depth_process_noise`."""
        return self.noise.depth_process_noise(psi)

    def delay_variance(self, qdot, history=()) -> np.ndarray:
        """:meth:`estimators.noise.FilterNoise.delay_variance`."""
        return self.noise.delay_variance(qdot, history)

    def process_noise(self, psi, qdot, theta, dt, *, qdot_history=(), seen: bool = False) -> np.ndarray:
        """``Q = G (Sigma_q + Sigma_m + Sigma_d) G' + sigma_T^2 g_T g_T'`` with the flow's input Jacobians
        (:meth:`estimators.noise.FilterNoise.process_noise`)."""
        G, gT = self.input_jacobians(psi, qdot, theta, dt)
        return self.noise.process_noise(G, gT, qdot, psi, qdot_history=qdot_history, seen=seen)

    def measurement_noise(self, m: int) -> np.ndarray:
        return self.noise.measurement_noise(m)

    # -- the stateful layer ------------------------------------------------------------
    def reset(self, measurement: Measurement, z=None) -> EstimatorState:
        """Measured features; depths ``z`` (or ``measurement.z``) if given, else ``depth_guess`` with a large variance.

        Given depths get ``depth_std``; the guess ``depth_guess_std`` with correlation ``depth_guess_correlation``.
        """
        s = np.asarray(measurement.s, dtype=float)
        n = s.size // 2
        if not measurement.visible_mask().all():
            raise ValueError("every landmark point must be visible to reset a filter (its features start the state)")
        z = measurement.z if z is None else z
        nz = self.noise
        if z is None and nz.depth_guess is None:
            raise ValueError("z is required to reset without a depth_guess: the camera does not measure depth "
                             f"(create the {self.name} estimator with depth_guess=... metres to learn it)")
        if z is None:
            # One guess for the whole landmark: its error is shared by the points (correlation rho).
            rho = nz.depth_guess_correlation
            depths = np.full(n, nz.depth_guess)
            depth_cov = nz.depth_guess_std**2 * (rho * np.ones((n, n)) + (1.0 - rho) * np.eye(n))
        else:
            depths, depth_cov = np.asarray(z, dtype=float), nz.depth_std**2 * np.eye(n)
        psi = np.concatenate([s, depths])
        check_inputs(psi, np.zeros(3), 0.0, 1.0)
        R = self.measurement_noise(2 * n) if measurement.R is None else check_covariance("R", measurement.R, 2 * n)
        cov = np.zeros((3 * n, 3 * n))
        cov[: 2 * n, : 2 * n] = R
        cov[2 * n :, 2 * n :] = depth_cov
        return EstimatorState(psi=psi, cov=cov)

    def _checked_cov(self, state: EstimatorState) -> np.ndarray:
        psi = np.asarray(state.psi, dtype=float)
        if state.cov is None:
            raise ValueError(f"{self.name} needs a state with a covariance: start it with reset()")
        return check_covariance("cov", state.cov, psi.size)

    # -- parametrization (module docstring) -------------------------------------------
    def _depth_coordinate(self, z) -> np.ndarray:
        """The filter's depth coordinate of depths ``z``: ``1 / z`` (inverse depth) or ``z``; its own inverse."""
        z = np.asarray(z, dtype=float)
        return 1.0 / z if self.parametrization == "inverse-depth" else z.copy()

    def _depth_derivative(self, z) -> np.ndarray:
        """``d (depth coordinate) / d z``: ``-1 / z^2`` or 1."""
        z = np.asarray(z, dtype=float)
        return -1.0 / z**2 if self.parametrization == "inverse-depth" else np.ones_like(z)

    def _depth_scale(self, psi: np.ndarray) -> np.ndarray:
        """Diagonal of ``D = d phi / d psi``: ones on the features, :meth:`_depth_derivative` on the depths."""
        n = psi.size // 3
        return np.concatenate([np.ones(2 * n), self._depth_derivative(psi[2 * n :])])

    def _to_filter(self, psi: np.ndarray, cov: np.ndarray | None = None):
        """``psi -> phi`` (also batched), and ``cov -> D cov D`` with ``D = d phi / d psi`` at ``psi``."""
        phi = np.array(psi, dtype=float)
        n = phi.shape[-1] // 3
        phi[..., 2 * n :] = self._depth_coordinate(phi[..., 2 * n :])
        if cov is None:
            return phi
        d = self._depth_scale(np.asarray(psi, dtype=float))
        return phi, cov * np.outer(d, d)

    def _from_filter(self, phi: np.ndarray, P: np.ndarray | None = None):
        """The inverse of :meth:`_to_filter`, the covariance mapped at the same point (a lossless round trip)."""
        psi = self._to_filter(phi)  # 1/x is its own inverse
        if P is None:
            return psi
        d = self._depth_scale(psi)
        P = np.asarray(P / np.outer(d, d), dtype=float)
        return psi, 0.5 * (P + P.T)

    def _filter_flow(self, phi, qdot, theta, dt):
        """The flow in the filter's coordinates (``phi`` of shape ``(3n,)`` or ``(B, 3n)``)."""
        return self._to_filter(self.propagate(self._from_filter(phi), qdot, theta, dt))

    def _filter_prior(self, state: EstimatorState, qdot, theta, dt):
        """``(phi, P)`` of the state, the flow's mean ``psi1``, and ``Q`` mapped into the filter's coordinates at it."""
        psi = np.asarray(state.psi, dtype=float)
        cov = self._checked_cov(state)
        psi1 = self.propagate(psi, qdot, theta, dt)
        d1 = self._depth_scale(psi1)
        memory = filter_memory(state)
        Q = self.process_noise(psi, qdot, theta, dt, qdot_history=memory.qdot_history, seen=memory.seen)
        phi, P = self._to_filter(psi, cov)
        return psi, phi, P, psi1, Q * np.outer(d1, d1)

    def _measurement(self, state: EstimatorState, measurement: Measurement):
        """Indices of ``phi`` measured, the measured values and their noise covariance, in the filter's
        coordinates (``None`` if nothing is seen)."""
        psi = np.asarray(state.psi, dtype=float)
        n = psi.size // 3
        s = np.asarray(measurement.s, dtype=float)
        if s.shape != (2 * n,):
            raise ValueError(f"s must have shape ({2 * n},), got shape {s.shape}")
        mask = measurement.visible_mask()
        if not mask.any():
            return None
        feat = np.flatnonzero(np.repeat(mask, 2))
        if not np.isfinite(s[feat]).all():
            raise ValueError("s must be finite for the visible points")
        if measurement.R is not None:
            R_feat = check_covariance("R", measurement.R, 2 * n)[np.ix_(feat, feat)]
        else:
            R_feat = self.measurement_noise(feat.size)
        idx, values, blocks = [feat], [s[feat]], [R_feat]
        if measurement.z is not None:
            zm = np.asarray(measurement.z, dtype=float)
            if zm.shape != (n,):
                raise ValueError(f"z must have shape ({n},), got shape {zm.shape}")
            seen = np.flatnonzero(mask)
            if not (np.isfinite(zm[seen]).all() and (zm[seen] > 0).all()):
                raise ValueError("depth z must be finite and > 0 for the visible points")
            idx.append(2 * n + seen)
            # a measured depth z (std sigma) is 1/z with std sigma/z^2 in inverse depth (sigma << z)
            values.append(self._depth_coordinate(zm[seen]))
            blocks.append(np.diag((self._depth_derivative(zm[seen]) * self.noise.depth_std) ** 2))
        return np.concatenate(idx), np.concatenate(values), block_diag(*blocks)

    def _update_inputs(self, state: EstimatorState, measurement: Measurement):
        """What both filters' updates start from, in the filter's coordinates: ``(idx, values, R, phi, P)``
        of :meth:`_measurement` and the state, or ``None`` when no point is visible."""
        cov = self._checked_cov(state)
        meas = self._measurement(state, measurement)
        if meas is None:
            return None
        return (*meas, *self._to_filter(np.asarray(state.psi, dtype=float), cov))

    def _finish(self, state, phi, P, nis, dof, seen: bool = True) -> EstimatorState:
        """Depths kept in ``[min_depth, max_depth]`` (in the filter's coordinates), back to ``(psi, cov)``."""
        phi = np.array(phi, dtype=float)
        n = phi.size // 3
        lo, hi = sorted(self._depth_coordinate([self.min_depth, self.max_depth]))
        phi[2 * n :] = np.clip(phi[2 * n :], lo, hi)
        psi, cov = self._from_filter(phi, P)
        # seen: depth learnt from this update's features (none given), for the depth model error of predict
        memory = dataclasses.replace(filter_memory(state), nis=float(nis), nis_dof=int(dof), seen=bool(seen))
        return state.replace(psi=psi, cov=cov, memory=memory)


def _noise_field(name: str) -> property:
    return property(lambda self: getattr(self.noise, name), doc=f"The noise model's ``{name}`` (:class:`FilterNoise`).")


for _name in _NOISE_OPTIONS:  # read-only views of the noise model, as the filters' options were read before
    setattr(KalmanFilter, _name, _noise_field(_name))


@dataclass(frozen=True)
class FilterMemory:
    """What a filter carries between calls in ``EstimatorState.memory``.

    qdot_history: the last measured velocities (newest last), for the delay term of ``Q``;
    seen: the last update learnt depth from features (none given), for the depth model error;
    nis, nis_dof: the last update's normalized innovation squared and its degrees of freedom
    (``None`` and 0 before any update), for consistency checks.
    """

    qdot_history: tuple = ()
    seen: bool = False
    nis: float | None = None
    nis_dof: int = 0


def filter_memory(state: EstimatorState) -> FilterMemory:
    """The state's :class:`FilterMemory`; a mapping with its field names (a state made by hand) is read into
    one, and a state made by another estimator has none yet."""
    if isinstance(state.memory, FilterMemory):
        return state.memory
    known = {f.name: dict(state.memory or {})[f.name] for f in dataclasses.fields(FilterMemory) if f.name in (state.memory or {})}
    return FilterMemory(**{**known, "qdot_history": tuple(known.get("qdot_history", ()))})


def remember(state: EstimatorState, qdot) -> FilterMemory:
    """The memory after a prediction with ``qdot``: the velocity kept, ``seen`` cleared."""
    memory = filter_memory(state)
    history = (memory.qdot_history + (np.array(qdot, dtype=float),))[-DELAY_BASELINE_STEPS:]
    return dataclasses.replace(memory, qdot_history=history, seen=False)  # seen again by the next update

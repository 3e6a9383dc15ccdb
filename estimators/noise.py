r"""The noise model of the Kalman filters (:mod:`estimators.kalman`): what the sensors and the model get wrong.

One frozen :class:`FilterNoise` holds every noise option of ``ekf``, ``ukf`` and their pairings; the
filter keeps the mechanics (its flow, its parametrization, the depth bounds). ``docs/filters.md`` gives
the model::

    Q = G (Sigma_q + Sigma_m + Sigma_d) G' + sigma_T^2 g_T g_T'  (+ Q_z after an update that learnt depth)
    R = (feature_noise_px / pixels_per_unit)^2 I                 (+ depth_std^2 for given depths)

``Sigma_q``: the encoders' white noise; ``Sigma_m``: optional white model error; ``Sigma_d``: the error
of encoders that report ``(1 - a) q_k + a q_{k-1}`` (:meth:`FilterNoise.delay_variance`); ``sigma_T``:
the period's jitter; ``Q_z``: an optional relative random walk of the learnt depths.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from estimators._checks import positive, scalar, triple

#: exp-like's encoder noise (v m/s, omega rad/s, varpi rad/s), its period jitter (s) and 1 px of feature noise.
DEFAULT_VELOCITY_NOISE_STD = (0.002, 0.003, 0.003)
DEFAULT_PERIOD_JITTER_STD = 0.003
DEFAULT_FEATURE_NOISE_PX = 1.0
#: exp-like's encoders report (1 - a) q_k + a q_{k-1}: a fractional delay of a = 0.4 period.
DEFAULT_DELAY_FRACTION = 0.4
DEFAULT_DEPTH_PROCESS_REL = 0.0  # relative random walk of the learnt depths per period (optional, off)
#: Periods over which the delay error's velocity difference is estimated (:meth:`FilterNoise.delay_variance`).
DELAY_BASELINE_STEPS = 4


@dataclass(frozen=True, eq=False)
class FilterNoise:
    """The filters' noise options, checked when built (each error names its option).

    velocity_noise_std: encoder noise (v, omega, varpi), m/s and rad/s.
    model_velocity_std: the model-error term, extra white velocity noise (same units).
    period_jitter_std: standard deviation of the actual period around the nominal one, s.
    delay_fraction: the encoders' fractional delay ``a`` (in ``[0, 1)``).
    feature_noise_px, pixels_per_unit: feature noise in pixels and the conversion to units of ``f``
        (``None``: the filter takes ``robot.camera.PinholeCamera(f=f).pixels_per_unit``).
    depth_std: standard deviation of given depths (reset and updates), m.
    depth_guess, depth_guess_std: starting depth (m) when none is given (``None``: reset then needs
        depths, like every estimator), and its standard deviation (default half the guess).
    depth_guess_correlation: correlation of the points' depth errors under the one guess, in ``[0, 1)``.
    depth_process_rel: relative random walk of the learnt depths per period after an update (0: off).
    """

    velocity_noise_std: tuple = DEFAULT_VELOCITY_NOISE_STD
    model_velocity_std: tuple = (0.0, 0.0, 0.0)
    period_jitter_std: float = DEFAULT_PERIOD_JITTER_STD
    delay_fraction: float = DEFAULT_DELAY_FRACTION
    feature_noise_px: float = DEFAULT_FEATURE_NOISE_PX
    pixels_per_unit: float | None = None
    depth_std: float = 1e-5
    depth_guess: float | None = None
    depth_guess_std: float | None = None
    depth_guess_correlation: float = 0.9
    depth_process_rel: float = DEFAULT_DEPTH_PROCESS_REL

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        put("velocity_noise_std", triple("velocity_noise_std", self.velocity_noise_std))
        put("model_velocity_std", triple("model_velocity_std", self.model_velocity_std))
        put("period_jitter_std", positive("period_jitter_std", self.period_jitter_std, allow_zero=True))
        given = self.delay_fraction
        put("delay_fraction", positive("delay_fraction", given, allow_zero=True))
        if not self.delay_fraction < 1.0:
            raise ValueError(f"delay_fraction must be in [0, 1), got delay_fraction = {given!r}")
        put("feature_noise_px", positive("feature_noise_px", self.feature_noise_px))
        if self.pixels_per_unit is not None:
            put("pixels_per_unit", positive("pixels_per_unit", self.pixels_per_unit))
        put("depth_std", positive("depth_std", self.depth_std))
        if self.depth_guess is not None:
            put("depth_guess", positive("depth_guess", self.depth_guess))
        if self.depth_guess_std is not None:
            put("depth_guess_std", positive("depth_guess_std", self.depth_guess_std))
        elif self.depth_guess is not None:
            put("depth_guess_std", 0.5 * self.depth_guess)
        put("depth_process_rel", positive("depth_process_rel", self.depth_process_rel, allow_zero=True))
        given = self.depth_guess_correlation
        put("depth_guess_correlation", scalar("depth_guess_correlation", given))
        if not 0.0 <= self.depth_guess_correlation < 1.0:
            raise ValueError(f"depth_guess_correlation must be in [0, 1), got depth_guess_correlation = {given!r}")

    def replace(self, **changes) -> "FilterNoise":
        """This noise model with ``changes`` (checked again); unknown names raise ``TypeError`` naming them. A new
        ``depth_guess`` without a ``depth_guess_std`` takes the default one, half the guess."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise TypeError(f"unknown filter option(s) {', '.join(map(repr, unknown))}; valid: "
                            f"{', '.join(f.name for f in dataclasses.fields(self))}")
        if "depth_guess" in changes and "depth_guess_std" not in changes and self.depth_guess is not None:
            changes["depth_guess_std"] = None  # the default follows the new guess
        return dataclasses.replace(self, **changes)

    def for_focal(self, f: float) -> "FilterNoise":
        """With ``pixels_per_unit`` filled in for a camera of focal length ``f`` if it was left ``None``."""
        if self.pixels_per_unit is not None:
            return self
        from robot.camera import PinholeCamera

        return dataclasses.replace(self, pixels_per_unit=PinholeCamera(f=f).pixels_per_unit)

    @property
    def feature_std(self) -> float:
        """Feature noise in units of ``f``."""
        return self.feature_noise_px / self.pixels_per_unit

    def measurement_noise(self, m: int) -> np.ndarray:
        """``R`` of ``m`` feature coordinates: ``feature_std^2 I``."""
        return np.eye(m) * self.feature_std**2

    def delay_variance(self, qdot, history=()) -> np.ndarray:
        """``Sigma_d``: variance of the error ``a (q_{k-1} - q_k)`` of encoders with a fractional delay ``a``.

        ``q_k - q_{k-1}`` is estimated by the slope of the measured velocities over the last
        ``j <= DELAY_BASELINE_STEPS`` periods, ``(qdot - history[0]) / j`` (``history``: the previous
        measured velocities, oldest first). The longer baseline divides the noise of the difference
        by ``j^2``, ``2 sigma_q^2 / j^2``, which is removed (not below 0). Zero without a history.
        """
        a = self.delay_fraction
        history = np.asarray(history, dtype=float).reshape(-1, 3) if len(history) else np.zeros((0, 3))
        if a == 0 or history.shape[0] == 0:
            return np.zeros(3)
        j = history.shape[0]
        slope = (np.asarray(qdot, dtype=float) - history[0]) / j
        return np.maximum((a * slope) ** 2 - 2.0 * (a * self.velocity_noise_std / j) ** 2, 0.0)

    def depth_process_noise(self, psi) -> np.ndarray:
        """``Q_z = r^2 (rho z z' + (1 - rho) diag(z^2))`` on the depths, ``r = depth_process_rel``."""
        psi = np.asarray(psi, dtype=float)
        n = psi.size // 3
        z = psi[2 * n :]
        rho = self.depth_guess_correlation
        Qz = self.depth_process_rel**2 * (rho * np.outer(z, z) + (1.0 - rho) * np.diag(z**2))
        Q = np.zeros((psi.size, psi.size))
        Q[2 * n :, 2 * n :] = Qz
        return Q

    def process_noise(self, G, gT, qdot, psi, *, qdot_history=(), seen: bool = False) -> np.ndarray:
        """``Q = G (Sigma_q + Sigma_m + Sigma_d) G' + sigma_T^2 g_T g_T'`` from the flow's input Jacobians ``G``
        and ``g_T``; ``seen``: add the depth model error ``Q_z`` of ``psi``."""
        var = self.velocity_noise_std**2 + self.model_velocity_std**2 + self.delay_variance(qdot, qdot_history)
        Q = (G * var) @ G.T + self.period_jitter_std**2 * np.outer(gT, gT)
        if seen and self.depth_process_rel > 0:
            Q = Q + self.depth_process_noise(psi)
        return Q

"""The explicit midpoint rule (second-order Runge-Kutta) on eq. (5), as a visloss plugin.

Over one period ``[0, dt]`` the robot's velocities ``qdot = (v, omega, varpi)``
are held, so the pan angle moves as ``theta(t) = theta_k + varpi t``. With
``h = dt / substeps``, each sub-step is

    k1 = psi_dot(psi, qdot, theta(t))
    k2 = psi_dot(psi + h/2 k1, qdot, theta(t + h/2))
    psi <- psi + h k2

where ``psi_dot`` is eq. (4)'s right-hand side, ``L_(psi) J_r(theta) qdot``
(:func:`robot.interaction.psi_dot`). The base class checks the inputs and the
result; this class only does the arithmetic.
"""

from __future__ import annotations

import numpy as np

from estimators import Estimator
from robot.interaction import psi_dot


class MidpointEstimator(Estimator):
    """Explicit midpoint rule on eq. (5); order 2, batched, ``substeps`` sub-steps a period (default 4)."""

    name = "midpoint"
    order = 2
    batched = True

    def __init__(self, substeps: int = 4, **kwargs):
        super().__init__(**kwargs)  # geometry=..., f=... (or Dx, Cx, Cy, f)
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got substeps = {substeps!r}")
        self.substeps = substeps

    def _propagate(self, psi, qdot, theta, dt):
        # Validated 2-D arrays: psi (B, 3n) with z > 0; qdot (B|1, 3); theta, dt (B|1,).
        h = (dt / self.substeps)[:, None]
        qdot = np.broadcast_to(qdot, (psi.shape[0], 3))
        varpi = qdot[:, 2:3]
        t = np.zeros_like(h)
        for _ in range(self.substeps):
            k1 = psi_dot(psi, qdot, (theta[:, None] + varpi * t)[:, 0], self.geometry, self.f)
            k2 = psi_dot(psi + 0.5 * h * k1, qdot, (theta[:, None] + varpi * (t + 0.5 * h))[:, 0], self.geometry, self.f)
            psi = psi + h * k2
            t = t + h
        return psi

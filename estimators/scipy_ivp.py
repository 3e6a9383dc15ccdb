"""``scipy.integrate.solve_ivp`` on eq. (5), one call per sample and period.

This is the tool a user would otherwise reach for, and (with DOP853 at
rtol = atol = 1e-12) the numerical reference of ``visloss validate``.
"""

from __future__ import annotations

import numpy as np
import scipy.integrate
from scipy.integrate import solve_ivp

from estimators._checks import raise_if_depth_crossing
from estimators.base import Estimator
from robot.interaction import psi_dot


class ScipyEstimator(Estimator):
    """Adaptive ``solve_ivp`` (DOP853 by default) over each period."""

    name = "scipy"
    order = 8  # DOP853, the default method; an instance reports its own method's
    batched = False

    def __init__(self, geometry=None, *, method: str = "DOP853", rtol: float = 1e-10, atol: float = 1e-10, **kwargs):
        super().__init__(geometry, **kwargs)
        for key, value in (("rtol", rtol), ("atol", atol)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be > 0, got {key} = {value!r}")
        solver = getattr(scipy.integrate, method, None) if isinstance(method, str) else method
        if not (isinstance(solver, type) and issubclass(solver, scipy.integrate.OdeSolver)):
            raise ValueError(f"method must name a scipy.integrate.OdeSolver (RK45, DOP853, Radau, ...), got method = {method!r}")
        self.method, self.rtol, self.atol = method, float(rtol), float(atol)
        # the order of the method's solution; Radau, BDF and LSODA vary theirs (None: adaptive)
        self.order = getattr(solver, "order", None)

    def _propagate(self, psi, qdot, theta, dt):
        q, th0 = qdot[0], float(theta[0])
        g, f = self.geometry, self.f

        def rhs(t, y):
            return psi_dot(y, q, th0 + q[2] * t, g, f)

        sol = solve_ivp(rhs, (0.0, float(dt[0])), psi[0], method=self.method, rtol=self.rtol, atol=self.atol)
        if not sol.success:
            raise_if_depth_crossing(psi, qdot, theta, dt, g, f, RuntimeError(f"solve_ivp failed: {sol.message}"))
        return sol.y[:, -1][None]

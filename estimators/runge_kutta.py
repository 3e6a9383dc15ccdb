"""Explicit numerical integration of eq. (5): the schemes of refs [17][18].

Euler and RK4 are the same routine with a different Butcher tableau, as on
the robot: one step per control period by default, ``substeps`` to refine.
Adams-Bashforth-Moulton (ref. [18]) is a 4-step predictor-corrector started
by RK4, taken over ``substeps`` steps inside the period so that
``propagate`` stays pure (no history is carried between periods).

The right-hand side is eq. (4) with ``J_r(theta(t))`` and
``theta(t) = theta_k + varpi t``, as in eq. (5).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from estimators.base import Estimator
from robot.interaction import psi_dot


def _rhs(psi, qdot, theta_k, t, geometry, f):
    return psi_dot(psi, qdot, theta_k + qdot[:, 2] * t, geometry, f)


def rk_step(psi, qdot, theta_k, t, h, geometry, f, a, b, c):
    """One explicit Runge-Kutta step of size ``h`` (``(B,)``) from time ``t`` with tableau ``(a, b, c)``."""
    hh = h[:, None]
    stages = []
    for i in range(len(b)):
        y = psi
        for j in range(i):
            if a[i][j]:
                y = y + hh * (a[i][j] * stages[j])
        stages.append(_rhs(y, qdot, theta_k, t + c[i] * h, geometry, f))
    incr = sum(bi * k for bi, k in zip(b, stages) if bi)
    return psi + hh * incr


def _check_substeps(substeps) -> int:
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got substeps = {substeps!r}")
    return int(substeps)


class RungeKuttaEstimator(Estimator):
    """Fixed-step explicit Runge-Kutta on eq. (5); subclasses give the tableau."""

    A: ClassVar[tuple[tuple[float, ...], ...]]
    B: ClassVar[tuple[float, ...]]
    C: ClassVar[tuple[float, ...]]
    default_substeps: ClassVar[int] = 1

    def __init__(self, geometry=None, *, substeps: int | None = None, **kwargs):
        super().__init__(geometry, **kwargs)
        self.substeps = _check_substeps(self.default_substeps if substeps is None else substeps)

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f", substeps={self.substeps})"

    def _propagate(self, psi, qdot, theta, dt):
        qdot = np.broadcast_to(qdot, (psi.shape[0], 3))
        h = np.broadcast_to(dt, (psi.shape[0],)) / self.substeps
        t = np.zeros_like(h)
        for _ in range(self.substeps):
            psi = rk_step(psi, qdot, theta, t, h, self.geometry, self.f, self.A, self.B, self.C)
            t = t + h
        return psi


class EulerEstimator(RungeKuttaEstimator):
    """Explicit Euler on eq. (5) (refs [17][18]); order 1."""

    name = "euler"
    order = 1
    A = ((0.0,),)
    B = (1.0,)
    C = (0.0,)


class RK4Estimator(RungeKuttaEstimator):
    """Classical fourth-order Runge-Kutta on eq. (5) (ref. [18]); order 4."""

    name = "rk4"
    order = 4
    A = ((0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0))
    B = (1 / 6, 1 / 3, 1 / 3, 1 / 6)
    C = (0.0, 0.5, 0.5, 1.0)


# Adams-Bashforth (predictor) and Adams-Moulton (corrector) weights of order 4, newest first.
_AB4 = np.array([55.0, -59.0, 37.0, -9.0]) / 24.0
_AM4 = np.array([9.0, 19.0, -5.0, 1.0]) / 24.0


class AdamsBashforthMoultonEstimator(Estimator):
    """Adams-Bashforth-Moulton predictor-corrector of order 4 on eq. (5) (ref. [18]).

    The first three sub-steps are RK4 (the multi-step method needs a history);
    with ``substeps <= 3`` the method is RK4 throughout. Default: 8 sub-steps.
    """

    name = "abm4"
    order = 4

    def __init__(self, geometry=None, *, substeps: int | None = None, **kwargs):
        super().__init__(geometry, **kwargs)
        self.substeps = _check_substeps(8 if substeps is None else substeps)

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f", substeps={self.substeps})"

    def _propagate(self, psi, qdot, theta, dt):
        qdot = np.broadcast_to(qdot, (psi.shape[0], 3))
        h = np.broadcast_to(dt, (psi.shape[0],)) / self.substeps
        hh = h[:, None]
        g, f = self.geometry, self.f
        rk4 = RK4Estimator
        t = np.zeros_like(h)
        history = [_rhs(psi, qdot, theta, t, g, f)]  # newest first
        for k in range(self.substeps):
            if k < 3:
                psi = rk_step(psi, qdot, theta, t, h, g, f, rk4.A, rk4.B, rk4.C)
            else:
                # P: y* = y + h sum(AB4 f);  E: f*;  C: y = y + h sum(AM4 [f*, f...])
                pred = psi + hh * sum(w * d for w, d in zip(_AB4, history))
                f_pred = _rhs(pred, qdot, theta, t + h, g, f)
                psi = psi + hh * sum(w * d for w, d in zip(_AM4, [f_pred] + history[:3]))
            t = t + h
            history = [_rhs(psi, qdot, theta, t, g, f)] + history[:3]
        return psi

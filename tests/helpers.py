"""What the tests share: seeded random draws, singular inputs, references and per-estimator tolerances.

Imported by the test modules as ``helpers`` (pytest puts ``tests/`` on the path); fixtures live in
``conftest.py``.

Two references, independent of the estimators under test:

- :func:`robot.geometric_flow`: back-project, move the robot exactly, re-project
  (never uses eq. (4));
- :func:`ivp_reference`: scipy's DOP853 at rtol = atol = 1e-12 on eq. (4)-(5)
  (:func:`robot.psi_dot` with ``theta(t) = theta_k + varpi t``).

Every random draw goes through a seeded ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

import estimators
import robot
from experiments.studies.cases import SINGULAR_INPUTS, relative_error
from robot.geometry import PAPER_SIM_GEOMETRY, RobotGeometry

#: where the tests' own files are, whichever folder of ``tests/`` a test module sits in
TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
DATA = TESTS / "data"
LAYOUTS = TESTS / "layouts"

SEED = 20080922  # IROS 2008

#: Geometries used by the tests: the paper-sim robot with f = 1, and one with every
#: length different (and a negative C_x) and f != 1, so that a swapped or dropped
#: parameter shows.
GEOMETRIES = {
    "paper": (PAPER_SIM_GEOMETRY, 1.0),
    "other": (RobotGeometry(Dx=0.2, Cx=-0.03, Cy=0.04), 1.5),
}

#: The periods drawn by :func:`random_inputs`.
DTS = (0.01, 0.02, 0.05, 0.1, 0.2)


def random_state(rng: np.random.Generator, n: int) -> np.ndarray:
    """A valid ``psi`` of n points: X, Y in [-0.6, 0.6] (units of f), z in [0.8, 4] m."""
    X = rng.uniform(-0.6, 0.6, n)
    Y = rng.uniform(-0.6, 0.6, n)
    z = rng.uniform(0.8, 4.0, n)
    return np.concatenate([np.column_stack([X, Y]).ravel(), z])


def random_inputs(rng: np.random.Generator):
    """``(qdot, theta, dt)``: v in [-0.5, 0.5] m/s, omega, varpi in [-1, 1] rad/s,
    theta in [-pi/2, pi/2], dt in :data:`DTS`.

    With :func:`random_state` no depth can reach 0 within a period: the camera
    turns by at most 0.4 rad and moves by at most 0.1 m (plus the pan offset), so
    ``z`` stays above ``0.8 (cos 0.4 - 0.6 sin 0.4) - 0.13 > 0.4``.
    """
    qdot = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)])
    theta = rng.uniform(-math.pi / 2, math.pi / 2)
    dt = float(rng.choice(DTS))
    return qdot, theta, dt


def random_case(rng: np.random.Generator, n: int):
    """``(psi, qdot, theta, dt)`` for one sample."""
    psi = random_state(rng, n)
    return (psi, *random_inputs(rng))


def random_batch(rng: np.random.Generator, B: int, n: int):
    """``(psi (B, 3n), qdot (B, 3), theta (B,), dt (B,))``."""
    cases = [random_case(rng, n) for _ in range(B)]
    psi, qdot, theta, dt = (np.array([c[k] for c in cases]) for k in range(4))
    return psi, qdot, theta, dt


def _singular_qdots():
    """qdot at and 1e-6, 1e-9, 1e-12 away from each singular input of the printed eq. (6)
    (:data:`experiments.studies.cases.SINGULAR_INPUTS`), with the signs mirrored and a few exact zeros."""
    out = list(SINGULAR_INPUTS.values())
    for d in (0.0, 1e-6, 1e-9, 1e-12):
        out += [(0.3, -d, -0.2), (-0.3, -0.4 - d, 0.4), (0.3, d, -d), (d, -d, d)]
    out += [(0.0, 0.0, 0.0), (1e-9, 1e-12, -1e-12), (0.0, 0.0, 0.5), (0.5, 0.0, 0.0)]
    return [tuple(float(x) for x in q) for q in dict.fromkeys(out)]


SINGULAR_QDOTS = _singular_qdots()

#: Tolerances each estimator is entitled to against both references, in the metric
#: :func:`rel_err` (max abs error / max(1, max abs value)), for one period of at most
#: 50 ms; :func:`tolerance` scales the schemes' tolerance as dt**(order+1) above that
#: (their local error). Largest errors observed over 1200 seeded draws of
#: :func:`random_case` (both geometries, n = 1, 4, 9, every dt of DTS, scaled back
#: to 50 ms), and at every SINGULAR_QDOTS entry:
ESTIMATOR_TOLERANCE = {
    # closed form: observed 2.4e-13 (the DOP853 reference's own error; 1e-15 vs
    # geometric_flow); 1e-9 is the contract's "exact" tier, far above round-off.
    "exact": 1e-9,
    # CVODES Adams at rtol = atol = 1e-12: observed 7.4e-11 (6e-11 at dt = 0.2).
    "casadi": 1e-9,
    # solve_ivp DOP853 at its default rtol = atol = 1e-10: observed 2.2e-11.
    "scipy": 1e-9,
    # RK4, one step of 50 ms: observed 5.6e-7.
    "rk4": 2e-6,
    # ABM4 with its default 8 sub-steps: observed 3.0e-9.
    "abm4": 1e-8,
    # explicit Euler, one step of 50 ms: observed 5.0e-3.
    "euler": 2e-2,
}

#: Estimators whose answer is a reference-quality solution of eq. (5), not a scheme
#: with a step-size error.
REFERENCE_TIER = ("exact", "casadi", "scipy")


def estimator_tolerance(name: str) -> float:
    """Tolerance at dt <= 50 ms; for an unknown (plugin) estimator, by its declared properties."""
    if name in ESTIMATOR_TOLERANCE:
        return ESTIMATOR_TOLERANCE[name]
    caps = estimators.capabilities(name)
    if caps.flow is not None:  # a filter's mean is its flow's, or (UKF) its sigma points' mean: ~6e-6 off in 50 ms
        return max(estimator_tolerance(caps.flow), 2e-5)
    return ESTIMATOR_TOLERANCE["exact"] if caps.exact else ESTIMATOR_TOLERANCE["euler"]


def scheme_order(name: str) -> int | None:
    """Order of the step-size error, None for the reference tier."""
    if name in REFERENCE_TIER:
        return None
    caps = estimators.create(name).capabilities  # the order its options give it
    if caps.flow is not None:  # a filter's mean is its flow's
        return scheme_order(caps.flow)
    return None if caps.exact else (caps.order or 1)


def tolerance(name: str, dt: float) -> float:
    """:data:`ESTIMATOR_TOLERANCE` at period ``dt``: schemes' local error grows as dt**(p+1)."""
    tol = estimator_tolerance(name)
    p = scheme_order(name)
    if p is not None and dt > 0.05:
        tol *= (dt / 0.05) ** (p + 1)
    return tol


#: max |got - want| / max(1, max |want|): relative for large values, absolute for small ones.
rel_err = relative_error


def ivp_reference(psi, qdot, theta, dt, geometry=PAPER_SIM_GEOMETRY, f=1.0, rtol=1e-12, atol=1e-12):
    """Eq. (5) integrated by scipy's DOP853 at rtol = atol = 1e-12 (one sample)."""
    psi = np.asarray(psi, dtype=float)
    q = np.asarray(qdot, dtype=float)
    theta = float(theta)

    def rhs(t, y):
        return robot.psi_dot(y, q, theta + q[2] * t, geometry, f)

    sol = solve_ivp(rhs, (0.0, float(dt)), psi, method="DOP853", rtol=rtol, atol=atol)
    assert sol.success, sol.message
    return sol.y[:, -1]


def geometric_reference(psi, qdot, theta, dt, geometry=PAPER_SIM_GEOMETRY, f=1.0):
    return robot.geometric_flow(psi, qdot, theta, dt, geometry, f)


def make_estimator(name: str, geometry=PAPER_SIM_GEOMETRY, f: float = 1.0, **options):
    return estimators.create(name, Dx=geometry.Dx, Cx=geometry.Cx, Cy=geometry.Cy, f=f, **options)


def xz_invariant(psi) -> np.ndarray:
    """``X_i z_i`` for each point (``f x_i``: constant over a period)."""
    psi = np.asarray(psi, dtype=float)
    n = psi.shape[-1] // 3
    return psi[..., 0 : 2 * n : 2] * psi[..., 2 * n :]

"""Properties of the exact flow (and CasADi's) over hypothesis-drawn inputs.

``derandomize=True``: the examples are a fixed function of the test, so every run
sees the same inputs (seeded), and nothing is written to a database.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import estimators
import robot

from tests.helpers import rel_err, xz_invariant


def _settings(max_examples):
    return settings(max_examples=max_examples, deadline=None, derandomize=True, database=None)


def _finite(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def states(draw, max_n=5, n=None):
    """psi of n (default: 1..max_n) points, X, Y in [-0.6, 0.6], z in [0.8, 4]."""
    n = draw(st.integers(1, max_n)) if n is None else n
    X = draw(st.lists(_finite(-0.6, 0.6), min_size=n, max_size=n))
    Y = draw(st.lists(_finite(-0.6, 0.6), min_size=n, max_size=n))
    z = draw(st.lists(_finite(0.8, 4.0), min_size=n, max_size=n))
    return np.concatenate([np.column_stack([X, Y]).ravel(), z])


# velocities that hit the singular inputs of the printed eq. (6) often
_near_zero = st.sampled_from([0.0, -0.0, 1e-12, -1e-9, 1e-6])


@st.composite
def qdots(draw):
    v = draw(st.one_of(_finite(-0.5, 0.5), _near_zero))
    w = draw(st.one_of(_finite(-1.0, 1.0), _near_zero))
    p = draw(st.one_of(_finite(-1.0, 1.0), _near_zero, st.just(-w), st.just(-w + 1e-12)))
    return np.array([v, w, p])


thetas = _finite(-np.pi / 2, np.pi / 2)
# each period <= 0.1 s: with these states no depth reaches 0, even over two periods
# (the camera turns by <= 0.4 rad and moves by <= 0.12 m: z stays above 0.4)
periods = _finite(0.005, 0.1)

EXACT = estimators.create("exact")


@_settings(200)
@given(psi=states(), qdot=qdots(), theta=thetas, dt1=periods, dt2=periods)
def test_exact_flow_composes(psi, qdot, theta, dt1, dt2):
    """psi(dt1 + dt2) = flow(dt2) of flow(dt1), the pan angle advanced by varpi dt1."""
    two = EXACT.propagate(EXACT.propagate(psi, qdot, theta, dt1), qdot, theta + qdot[2] * dt1, dt2)
    one = EXACT.propagate(psi, qdot, theta, dt1 + dt2)
    # exact maps compose exactly; observed <= 6.4e-16 over 500 draws
    assert rel_err(two, one) <= 1e-10


CASADI = estimators.create("casadi")


@_settings(25)
@given(psi=states(max_n=3), qdot=qdots(), theta=thetas, dt1=periods, dt2=periods)
def test_casadi_flow_composes(psi, qdot, theta, dt1, dt2):
    two = CASADI.propagate(CASADI.propagate(psi, qdot, theta, dt1), qdot, theta + qdot[2] * dt1, dt2)
    one = CASADI.propagate(psi, qdot, theta, dt1 + dt2)
    # CVODES at rtol = atol = 1e-12, three runs: observed <= 1.4e-11 over 500 draws
    assert rel_err(two, one) <= 1e-8
    # and it is the exact flow to its tolerance (ESTIMATOR_TOLERANCE["casadi"])
    assert rel_err(one, EXACT.propagate(psi, qdot, theta, dt1 + dt2)) <= 1e-9


@_settings(200)
@given(psi=states(), qdot=qdots(), theta=thetas, dt=periods)
def test_exact_conserves_xz(psi, qdot, theta, dt):
    out = EXACT.propagate(psi, qdot, theta, dt)
    # X1 = X z / z1 by construction: X1 z1 = X z to two roundings
    np.testing.assert_allclose(xz_invariant(out), xz_invariant(psi), rtol=1e-12, atol=1e-15)


@_settings(100)
@given(psi=states(), qdot=qdots(), theta=thetas, dt=periods)
def test_exact_matches_geometric_flow(psi, qdot, theta, dt):
    # the contract's exact tier (observed ~1e-15)
    assert rel_err(EXACT.propagate(psi, qdot, theta, dt), robot.geometric_flow(psi, qdot, theta, dt)) <= 1e-9


@st.composite
def batches(draw):
    """B samples of n points each, with their own qdot, theta and dt."""
    n = draw(st.integers(1, 4))
    B = draw(st.integers(1, 6))
    P = np.stack([draw(states(n=n)) for _ in range(B)])
    Q = np.stack([draw(qdots()) for _ in range(B)])
    T = np.array([draw(thetas) for _ in range(B)])
    D = np.array([draw(periods) for _ in range(B)])
    return P, Q, T, D


@_settings(100)
@given(batch=batches())
def test_exact_batched_equals_loop(batch):
    P, Q, T, D = batch
    out = EXACT.propagate(P, Q, T, D)
    assert out.shape == P.shape
    for b in range(P.shape[0]):
        # the array path and the float path: the same formulas, a few ulps apart
        np.testing.assert_allclose(out[b], EXACT.propagate(P[b], Q[b], T[b], D[b]), rtol=0, atol=1e-12)


@_settings(100)
@given(psi=states(), theta=thetas, dt=st.one_of(periods, _finite(0.1, 10.0)))
def test_exact_zero_velocity_is_identity(psi, theta, dt):
    # rotation by 0 and no translation: z is kept exactly, Y = (Y z) / z to an ulp
    np.testing.assert_allclose(EXACT.propagate(psi, np.zeros(3), theta, dt), psi, rtol=0, atol=1e-15)

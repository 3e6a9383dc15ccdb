"""Order of convergence of the schemes against the closed form, and the closed form at round-off.

As diffrax's ``test_ode_order``: fit the slope of log(error) against log(number of
sub-steps) and compare it to the declared order.
"""

from __future__ import annotations

import numpy as np
import pytest

import estimators
import robot

from tests.helpers import random_case

DT = 0.5  # long enough that RK4's error stays far above round-off (>= 1e-10 here)


def _convergence_cases(count=6, seed=1234):
    """Seeded cases in the asymptotic regime over 0.5 s: significant velocities
    (|v| in [0.3, 0.5] m/s, |omega| in [0.5, 1] rad/s) but a camera turning by at most
    0.3 rad (|omega + varpi| <= 0.6), points 1.5 m or more away. Faster turns with
    large features are still pre-asymptotic at 1-2 sub-steps (slopes 2.5-3.5 for RK4)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        X, Y, z = rng.uniform(-0.4, 0.4, 4), rng.uniform(-0.4, 0.4, 4), rng.uniform(1.5, 4.0, 4)
        psi = np.concatenate([np.column_stack([X, Y]).ravel(), z])
        v = rng.uniform(0.3, 0.5) * rng.choice([-1, 1])
        w = rng.uniform(0.5, 1.0) * rng.choice([-1, 1])
        p = -w + rng.uniform(-0.6, 0.6)
        out.append((psi, np.array([v, w, p]), rng.uniform(-np.pi / 2, np.pi / 2)))
    return out


CASES = _convergence_cases()


def _slope(substeps, errors) -> float:
    return float(-np.polyfit(np.log(substeps), np.log(errors), 1)[0])


#: Sub-step counts in each scheme's asymptotic range, and the slope margin. Observed slopes over 30 such
#: cases: euler 0.94 .. 1.06, rk4 3.81 .. 4.11, abm4 3.67 .. 3.86 (its RK4 start-up and corrector keep it
#: a little under 4).
SUBSTEPS = {"euler": ((1, 2, 4, 8, 16), 0.15), "rk4": ((1, 2, 4, 8), 0.3), "abm4": ((8, 16, 32, 64), 0.5)}


def test_every_fixed_order_scheme_is_checked():
    """Each registered estimator that declares an order and takes sub-steps has its convergence test."""
    fixed = [n for n in estimators.names()
             if estimators.capabilities(n).order and not estimators.capabilities(n).exact and "substeps" in
             estimators.get(n).__init__.__code__.co_varnames]
    assert fixed and set(fixed) <= set(SUBSTEPS), fixed


@pytest.mark.parametrize("case", range(len(CASES)))
@pytest.mark.parametrize("name", sorted(SUBSTEPS))
def test_order_of_convergence(name, case):
    """The fitted slope is the order the estimator declares (``properties()["order"]``)."""
    substeps, margin = SUBSTEPS[name]
    order = estimators.create(name).properties()["order"]
    psi, qdot, theta = CASES[case]
    exact = estimators.create("exact").propagate(psi, qdot, theta, DT)
    # the reference itself first: exact against the geometric flow, at round-off
    assert np.abs(exact - robot.geometric_flow(psi, qdot, theta, DT)).max() < 1e-13
    errors = [
        np.abs(estimators.create(name, substeps=s).propagate(psi, qdot, theta, DT) - exact).max() for s in substeps
    ]
    assert min(errors) > 1e-12, errors  # still above round-off: the slope means something
    assert all(e1 > e2 for e1, e2 in zip(errors, errors[1:])), errors  # monotone
    assert _slope(substeps, errors) == pytest.approx(order, abs=margin), errors


@pytest.mark.parametrize("dt", np.geomspace(1e-4, 0.5, 8))
def test_exact_error_is_round_off_for_every_dt(dt, rng):
    est = estimators.create("exact")
    worst = 0.0
    for k in range(15):
        psi, qdot, theta, _ = random_case(rng, (1, 4, 9)[k % 3])
        out = est.propagate(psi, qdot, theta, dt)
        worst = max(worst, np.abs(out - robot.geometric_flow(psi, qdot, theta, dt)).max())
    # observed 1.3e-15 for every dt (values are O(1)): 1e-13 leaves room for the
    # reference's own round-off, none for a truncation error
    assert worst < 1e-13


def test_substeps_option_is_validated():
    for name in ("euler", "rk4", "abm4"):
        for bad in (0, -1, 1.5, True, "2"):
            with pytest.raises(ValueError, match="substeps"):
                estimators.create(name, substeps=bad)
        assert estimators.create(name, substeps=3).substeps == 3
    assert estimators.create("euler").substeps == 1
    assert estimators.create("rk4").substeps == 1
    assert estimators.create("abm4").substeps == 8


def test_abm4_with_few_substeps_is_rk4(rng):
    """With substeps <= 3 ABM4 only takes its RK4 start-up steps."""
    psi, qdot, theta, dt = random_case(rng, 4)
    for s in (1, 2, 3):
        np.testing.assert_array_equal(
            estimators.create("abm4", substeps=s).propagate(psi, qdot, theta, dt),
            estimators.create("rk4", substeps=s).propagate(psi, qdot, theta, dt),
        )


def test_euler_one_step_is_psi_plus_dt_psi_dot(rng):
    psi, qdot, theta, dt = random_case(rng, 4)
    want = psi + dt * robot.psi_dot(psi, qdot, theta)
    np.testing.assert_allclose(estimators.create("euler").propagate(psi, qdot, theta, dt), want, rtol=0, atol=1e-15)


def _tableaux():
    from estimators.runge_kutta import RungeKuttaEstimator

    def subclasses(cls):
        for sub in cls.__subclasses__():
            yield sub
            yield from subclasses(sub)

    return sorted({c for c in subclasses(RungeKuttaEstimator) if hasattr(c, "B")}, key=lambda c: c.name)


#: Butcher's order conditions up to order 4: (the tree's elementary weight, 1 / its density).
def _order_conditions(A, b, c):
    A, b, c = np.asarray(A, dtype=float), np.asarray(b, dtype=float), np.asarray(c, dtype=float)
    return {
        1: [(b.sum(), 1.0)],
        2: [(b @ c, 1 / 2)],
        3: [(b @ c**2, 1 / 3), (b @ A @ c, 1 / 6)],
        4: [(b @ c**3, 1 / 4), (b @ (c * (A @ c)), 1 / 8), (b @ A @ c**2, 1 / 12), (b @ A @ A @ c, 1 / 24)],
    }


@pytest.mark.parametrize("cls", _tableaux(), ids=lambda c: c.name)
def test_runge_kutta_tableau_has_its_declared_order(cls):
    """Each Runge-Kutta estimator's tableau is explicit, consistent (``c_i = sum_j a_ij``) and satisfies every
    order condition up to its declared order and at least one of the next order fails (so it is not higher)."""
    A, b, c = np.asarray(cls.A, dtype=float), np.asarray(cls.B, dtype=float), np.asarray(cls.C, dtype=float)
    s = b.size
    assert A.shape == (s, s) and c.shape == (s,)
    assert np.allclose(np.triu(A), 0.0), "explicit: a_ij = 0 for j >= i"
    np.testing.assert_allclose(A.sum(axis=1), c, atol=1e-15)
    conditions = _order_conditions(A, b, c)
    for p in range(1, cls.order + 1):
        for got, want in conditions[p]:
            assert got == pytest.approx(want, abs=1e-14), (p, got, want)
    if cls.order + 1 in conditions:
        assert any(abs(got - want) > 1e-6 for got, want in conditions[cls.order + 1])

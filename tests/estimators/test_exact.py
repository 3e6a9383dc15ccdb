"""The exact estimator: against both references at and near every singular input,
and the model-notes facts about the printed eq. (6), reproduced from the paper."""

from __future__ import annotations

import math

import numpy as np
import pytest

import estimators
import robot
from estimators.exact import flow_coefficients

from tests.helpers import (
    GEOMETRIES,
    SINGULAR_QDOTS,
    geometric_reference,
    ivp_reference,
    make_estimator,
    random_batch,
    random_case,
    random_state,
    rel_err,
)

# The exact tier: the closed form is exact, so the only error is round-off (observed
# <= 2.4e-13 against DOP853 at 1e-12, which is the reference's own error, and ~1e-15
# against geometric_flow); 1e-9 is the contract's threshold for "exact".
EXACT_TOL = 1e-9


@pytest.mark.parametrize("geometry_name", sorted(GEOMETRIES))
@pytest.mark.parametrize("qdot", SINGULAR_QDOTS, ids=lambda q: "q=({:.0e},{:.0e},{:.0e})".format(*q))
def test_exact_at_singular_inputs(qdot, geometry_name, rng):
    geometry, f = GEOMETRIES[geometry_name]
    est = make_estimator("exact", geometry, f)
    qdot = np.array(qdot)
    for n, theta, dt in ((1, 0.0, 0.05), (4, rng.uniform(-1.5, 1.5), 0.2), (9, rng.uniform(-1.5, 1.5), 0.01)):
        psi = random_state(rng, n)
        out = est.propagate(psi, qdot, theta, dt)
        assert np.isfinite(out).all()
        geo = geometric_reference(psi, qdot, theta, dt, geometry, f)
        ivp = ivp_reference(psi, qdot, theta, dt, geometry, f)
        assert rel_err(out, geo) <= EXACT_TOL
        assert rel_err(out, ivp) <= EXACT_TOL
        # the batched (array) path at the same input
        outb = est.propagate(np.stack([psi, psi]), qdot, theta, dt)
        assert rel_err(outb[1], geo) <= EXACT_TOL


@pytest.mark.parametrize("geometry_name", sorted(GEOMETRIES))
def test_exact_generic_cases(geometry_name, rng):
    geometry, f = GEOMETRIES[geometry_name]
    est = make_estimator("exact", geometry, f)
    for k in range(40):
        psi, qdot, theta, dt = random_case(rng, (1, 4, 9)[k % 3])
        out = est.propagate(psi, qdot, theta, dt)
        assert rel_err(out, geometric_reference(psi, qdot, theta, dt, geometry, f)) <= EXACT_TOL
        assert rel_err(out, ivp_reference(psi, qdot, theta, dt, geometry, f)) <= EXACT_TOL


def test_exact_is_continuous_across_singular_inputs(rng):
    """Near a singular input the flow is within O(distance) of the flow at it."""
    est = estimators.create("exact")
    psi = random_state(rng, 4)
    for base in ((0.3, 0.0, 0.2), (0.3, 0.4, -0.4), (0.0, 0.0, 0.0)):
        at = est.propagate(psi, np.array(base), 0.3, 0.2)
        for d in (1e-6, 1e-9, 1e-12):
            near = est.propagate(psi, np.array(base) + d, 0.3, 0.2)
            # Lipschitz in qdot with a constant O(1) over 0.2 s: 10 d, plus round-off
            assert rel_err(near, at) <= 10 * d + 1e-14


# -- the printed eq. (6), written from the paper ------------------------------------


def eq6(psi, qdot, theta_k, tau, geometry, f, c1="printed"):
    """Eq. (6) of the paper, term by term; ``c1 = "corrected"`` flips the sign of c_1."""
    n = psi.size // 3
    Xk, Yk, zk = psi[0 : 2 * n : 2], psi[1 : 2 * n : 2], psi[2 * n :]
    v, w, p = (float(x) for x in qdot)
    Dx, Cx, Cy = geometry.Dx, geometry.Cx, geometry.Cy
    with np.errstate(all="ignore"):
        v_w = np.float64(v) / np.float64(w)  # inf or nan at omega = 0, as on paper
        A1 = w + p
        th = theta_k + p * tau  # theta(t) = varpi (t - t_k) + theta_k
        c1_printed = -Yk * zk / f + Dx * math.sin(theta_k) + v_w * math.cos(theta_k) - Cy
        c1_value = c1_printed if c1 == "printed" else -c1_printed
        c2 = zk + Dx * math.cos(theta_k) - v_w * math.sin(theta_k) + Cx
        z = c1_value * math.sin(A1 * tau) + c2 * math.cos(A1 * tau) - Dx * math.cos(th) + v_w * math.sin(th) - Cx
        zdot = (
            A1 * c1_value * math.cos(A1 * tau)
            - A1 * c2 * math.sin(A1 * tau)
            + Dx * p * math.sin(th)
            + v_w * p * math.cos(th)
        )
        Y = f * (zdot + v * math.cos(th) + Dx * w * math.sin(th) - Cy * A1) / (A1 * z)
        X = zk * Xk / z
    out = np.empty(3 * n)
    out[0 : 2 * n : 2], out[1 : 2 * n : 2], out[2 * n :] = X, Y, z
    return out


def _generic_cases(rng, count):
    """Cases away from the singular inputs: |omega| >= 0.2, |omega + varpi| >= 0.2."""
    out = []
    while len(out) < count:
        psi, qdot, theta, dt = random_case(rng, 4)
        if abs(qdot[1]) >= 0.2 and abs(qdot[1] + qdot[2]) >= 0.2:
            out.append((psi, qdot, theta, dt))
    return out


@pytest.mark.parametrize("geometry_name", sorted(GEOMETRIES))
def test_printed_eq6_has_the_wrong_sign_of_c1(geometry_name, rng):
    geometry, f = GEOMETRIES[geometry_name]
    exact = make_estimator("exact", geometry, f)
    n = 4
    for psi, qdot, theta, dt in _generic_cases(rng, 15):
        ref = ivp_reference(psi, qdot, theta, dt, geometry, f)
        printed = eq6(psi, qdot, theta, dt, geometry, f, c1="printed")
        corrected = eq6(psi, qdot, theta, dt, geometry, f, c1="corrected")
        # corrected c1: the closed form of eq. (5), observed ~5e-16 against DOP853 at 1e-12
        assert rel_err(corrected, ref) <= 1e-8
        assert rel_err(corrected, exact.propagate(psi, qdot, theta, dt)) <= 1e-8
        # printed c1: Y is off by O(1) (observed 0.4 .. 2.3 units of f)
        assert np.abs(printed[1 : 2 * n : 2] - ref[1 : 2 * n : 2]).max() > 0.1
        # ... and it does not even reproduce Y_k at tau -> 0
        start = eq6(psi, qdot, theta, 1e-12, geometry, f, c1="printed")
        assert np.abs(start[1 : 2 * n : 2] - psi[1 : 2 * n : 2]).max() > 0.1


@pytest.mark.parametrize(
    "qdot",
    [(0.3, 0.0, 0.2), (0.0, 0.0, 0.3), (0.3, 0.4, -0.4), (0.3, -0.25, 0.25), (0.0, 0.0, 0.0)],
    ids=["omega=0", "v=omega=0", "omega+varpi=0", "omega+varpi=0(b)", "all-zero"],
)
def test_printed_eq6_is_not_finite_at_singular_inputs_but_exact_is(qdot, rng):
    g, f = GEOMETRIES["paper"]
    psi = random_state(rng, 4)
    theta, dt = 0.4, 0.05
    printed = eq6(psi, qdot, theta, dt, g, f, c1="printed")
    corrected = eq6(psi, qdot, theta, dt, g, f, c1="corrected")
    assert not np.isfinite(printed).all()
    assert not np.isfinite(corrected).all()  # the sign of c1 is not the problem here
    out = estimators.create("exact").propagate(psi, np.array(qdot), theta, dt)
    assert np.isfinite(out).all()
    assert rel_err(out, geometric_reference(psi, qdot, theta, dt, g, f)) <= EXACT_TOL


def test_printed_form_loses_digits_near_omega_zero(rng):
    """At omega = 1e-9 the v/omega form cancels ~1e9-sized terms (model notes: ~7 digits lost)."""
    g, f = GEOMETRIES["paper"]
    worst_eq6, worst_exact = 0.0, 0.0
    for _ in range(5):
        psi = random_state(rng, 4)
        qdot, theta, dt = np.array([0.3, 1e-9, 0.4]), rng.uniform(-1, 1), 0.05
        ref = geometric_reference(psi, qdot, theta, dt, g, f)
        worst_eq6 = max(worst_eq6, rel_err(eq6(psi, qdot, theta, dt, g, f, c1="corrected"), ref))
        worst_exact = max(worst_exact, rel_err(estimators.create("exact").propagate(psi, qdot, theta, dt), ref))
    assert worst_eq6 > 1e-11  # observed ~3e-8
    assert worst_exact < 1e-14  # observed ~4e-16


# -- the implementation's two back-ends ----------------------------------------------


def _math_sinc(u):
    return math.sin(u) / u if u != 0.0 else 1.0


def test_flow_coefficients_math_and_numpy_agree(rng):
    Dx, Cx, Cy = 0.2, -0.03, 0.04
    cases = [tuple(q) + (rng.uniform(-1.5, 1.5), float(rng.choice([0.01, 0.05, 0.2]))) for q in SINGULAR_QDOTS]
    for _ in range(40):
        cases.append((*rng.uniform(-1, 1, 3), rng.uniform(-1.5, 1.5), rng.uniform(0.001, 0.5)))
    v, w, p, th, dt = (np.array(c) for c in zip(*cases))
    arrays = flow_coefficients(v, w, p, th, dt, Dx, Cx, Cy, np.sin, np.cos, robot.sinc)
    for i, case in enumerate(cases):
        scalars = flow_coefficients(*(float(x) for x in case), Dx, Cx, Cy, math.sin, math.cos, _math_sinc)
        for k, (a, s) in enumerate(zip(arrays, scalars)):
            assert isinstance(s, float)
            # the same expression tree; libm's and numpy's sin/cos/sinc may differ by an ulp
            assert abs(float(a[i]) - s) <= 1e-15 * max(1.0, abs(s)), (i, k, case)


def test_flow_coefficients_values():
    """The one-period map is a rotation by (omega + varpi) dt plus a translation."""
    Dx, Cx, Cy = 0.1, 0.05, 0.02
    ca, sa, bz, by, A, gnorm = flow_coefficients(0.0, 0.0, 0.0, 0.3, 0.05, Dx, Cx, Cy, math.sin, math.cos, _math_sinc)
    assert (ca, sa, bz, by, A, gnorm) == (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    ca, sa, bz, by, A, gnorm = flow_coefficients(0.3, 0.4, 0.2, 0.0, 0.5, Dx, Cx, Cy, math.sin, math.cos, _math_sinc)
    # to an ulp or two (0.4 + 0.2 is not 0.6 in binary)
    assert A == pytest.approx(0.6, abs=1e-15)
    assert (ca, sa) == (pytest.approx(math.cos(0.3), abs=1e-15), pytest.approx(math.sin(0.3), abs=1e-15))
    assert gnorm == pytest.approx(math.hypot(0.3, 0.4 * Dx), abs=1e-15)


def test_single_sample_path_equals_batched_path_across_chunks(rng):
    """The float path (one sample) and the blocked array path (2048 per block) agree."""
    est = estimators.create("exact")
    B = 2100  # more than one block
    psi, qdot, theta, dt = random_batch(rng, B, 3)
    out = est.propagate(psi, qdot, theta, dt)
    for b in list(range(0, B, 97)) + [2047, 2048, 2049, B - 1]:
        one = est.propagate(psi[b], qdot[b], theta[b], dt[b])
        # same formulas, math vs numpy: a few ulps
        np.testing.assert_allclose(out[b], one, rtol=1e-14, atol=1e-15, err_msg=f"sample {b}")
    assert rel_err(out[2048], robot.geometric_flow(psi[2048], qdot[2048], theta[2048], dt[2048])) <= EXACT_TOL


@pytest.mark.parametrize("batched", [False, True])
def test_overflow_is_an_error_not_an_inf(batched):
    """A finite input whose result overflows float64 (X = 1e308 while the point approaches) raises,
    naming the entry, on both the one-sample and the block path (which check their own result)."""
    est = estimators.create("exact")
    psi, qdot = np.array([1e308, 0.1, 2.0]), np.array([0.3, 0.5, 0.2])
    args = (psi[None], qdot[None], np.array([0.1]), np.array([0.05])) if batched else (psi, qdot, 0.1, 0.05)
    with pytest.raises(ValueError, match=r"overflowed.*psi\[0\]"):
        est.propagate(*args)


def test_input_check_is_exact_where_its_one_pass_test_is_not():
    """The one-pass input test (a sum, a minimum) only sends edge cases to the exact check: huge but
    finite entries pass, +inf with -inf is still named, and neither warns."""
    import warnings

    from estimators.base import check_inputs

    psi = np.array([1.5e308, 1.5e308, 2.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(check_inputs(psi, np.zeros(3), 0.0, 0.05)[0][0], psi)
        with pytest.raises(ValueError, match=r"\bpsi\b.*finite"):
            check_inputs(np.array([np.inf, -np.inf, 2.0]), np.zeros(3), 0.0, 0.05)

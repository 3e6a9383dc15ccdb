"""The contract every registered estimator (built-ins and plugins) must meet.

Parametrized over :func:`estimators.names` at collection time, so an installed
plugin is tested like the built-ins (see ``estimators/base.py``, step 6).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import estimators
import robot
from estimators import DepthCrossingError

from tests.helpers import (
    GEOMETRIES,
    REFERENCE_TIER,
    geometric_reference,
    ivp_reference,
    make_estimator,
    random_batch,
    random_case,
    rel_err,
    tolerance,
    xz_invariant,
)

NAMES = estimators.names()
PROPERTY_KEYS = {"name", "order", "exact", "batched", "differentiable", "provides_covariance", "baseline",
                 "learns_depth", "flow"}


@pytest.fixture(params=NAMES)
def name(request):
    return request.param


def _is_exact_tier(name: str) -> bool:
    return bool(type(estimators.create(name)).exact)


def _skip_baseline(name: str) -> None:
    """Baselines (hold-last) do not reconstruct the motion: only their interface is checked here."""
    if type(estimators.create(name)).baseline:
        pytest.skip(f"{name} is a baseline: accuracy does not apply (see test_baseline_holds_the_state)")


# -- declared properties -------------------------------------------------------------


def test_properties_declared(name):
    est = estimators.create(name)
    assert isinstance(est, estimators.Estimator)
    props = type(est).properties()
    assert set(props) == PROPERTY_KEYS
    assert props["name"] == name
    for key in ("exact", "batched", "differentiable", "provides_covariance", "baseline", "learns_depth"):
        assert isinstance(props[key], bool), key
    # the registry's spec declares what the estimator built with no options has
    assert dict(estimators.spec(name).properties) == est.properties()
    if props["learns_depth"]:
        assert props["provides_covariance"]  # learning depth from features needs a covariance
    assert props["order"] is None or (isinstance(props["order"], int) and props["order"] >= 1)
    if props["exact"]:
        assert props["order"] is None  # a closed form has no step-size order
    caps = est.capabilities
    assert caps == estimators.capabilities(name) == estimators.spec(name).capabilities
    if caps.flow is not None:  # a filter over a registered flow: never exact itself, and its flow is no filter
        assert caps.provides_covariance and not caps.exact and caps.flow in estimators.names()
        assert not estimators.capabilities(caps.flow).provides_covariance


# -- accuracy against both references ------------------------------------------------


@pytest.mark.parametrize("geometry_name", sorted(GEOMETRIES))
def test_against_both_references(name, geometry_name, rng):
    _skip_baseline(name)
    geometry, f = GEOMETRIES[geometry_name]
    est = make_estimator(name, geometry, f)
    for k in range(20):
        n = (1, 4, 9)[k % 3]
        psi, qdot, theta, dt = random_case(rng, n)
        out = est.propagate(psi, qdot, theta, dt)
        geo = geometric_reference(psi, qdot, theta, dt, geometry, f)
        ivp = ivp_reference(psi, qdot, theta, dt, geometry, f)
        # the references agree with each other far below any tolerance (observed 2.4e-13)
        assert rel_err(ivp, geo) < 1e-11
        tol = tolerance(name, dt)  # see ESTIMATOR_TOLERANCE in helpers.py
        err = max(rel_err(out, geo), rel_err(out, ivp))
        assert err <= tol, f"case {k}: n={n}, qdot={qdot}, theta={theta}, dt={dt}: err {err:.2e} > {tol:.1e}"


@pytest.mark.parametrize("baseline", [n for n in NAMES if type(estimators.create(n)).baseline])
def test_baseline_holds_the_state(baseline, rng):
    """A baseline's propagation is the identity (hold-last keeps the last measurement), bit for bit."""
    est = estimators.create(baseline)
    psi, qdot, theta, dt = random_case(rng, 9)
    assert np.array_equal(est.propagate(psi, qdot, theta, dt), psi)


# -- shapes and batching -------------------------------------------------------------


def test_output_shape_single_and_batched(name, rng):
    est = estimators.create(name)
    for n in (1, 4):
        psi, qdot, theta, dt = random_case(rng, n)
        out = est.propagate(psi, qdot, theta, dt)
        assert out.shape == psi.shape == (3 * n,)
        assert out.dtype == np.float64
        out1 = est.propagate(psi[None], qdot, theta, dt)
        assert out1.shape == (1, 3 * n)
        P, Q, T, D = random_batch(rng, 3, n)
        assert est.propagate(P, Q, T, D).shape == (3, 3 * n)
    # list inputs are accepted as arrays
    assert est.propagate([0.1, -0.2, 2.0], [0.1, 0.2, 0.3], 0.1, 0.05).shape == (3,)


@pytest.mark.parametrize(
    "qdot_batched, theta_batched, dt_batched",
    list(itertools.product([True, False], repeat=3)),
    ids=lambda b: "B" if b else "1",
)
def test_batched_equals_loop(name, qdot_batched, theta_batched, dt_batched, rng):
    est = estimators.create(name)
    B, n = 5, 4
    psi, qdot, theta, dt = random_batch(rng, B, n)
    q_arg = qdot if qdot_batched else qdot[0]
    th_arg = theta if theta_batched else float(theta[0])
    dt_arg = dt if dt_batched else float(dt[0])
    out = est.propagate(psi, q_arg, th_arg, dt_arg)
    assert out.shape == (B, 3 * n)
    for b in range(B):
        one = est.propagate(
            psi[b],
            qdot[b] if qdot_batched else qdot[0],
            theta[b] if theta_batched else theta[0],
            dt[b] if dt_batched else dt[0],
        )
        # the same map on the same numbers: only evaluation order may differ (1e-12)
        np.testing.assert_allclose(out[b], one, rtol=0, atol=1e-12, err_msg=f"sample {b}")


def test_batch_of_length_one_broadcast_arrays(name, rng):
    """qdot (1, 3), theta (1,) and dt (1,) broadcast over the batch."""
    est = estimators.create(name)
    psi, qdot, theta, dt = random_batch(rng, 3, 2)
    out = est.propagate(psi, qdot[:1], theta[:1], dt[:1])
    want = est.propagate(psi, qdot[0], float(theta[0]), float(dt[0]))
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-12)


# -- purity --------------------------------------------------------------------------


def test_propagate_is_pure(name, rng):
    est = estimators.create(name)
    repr_before = repr(est)
    for batched in (False, True):
        if batched:
            psi, qdot, theta, dt = random_batch(rng, 4, 3)
        else:
            psi, qdot, theta, dt = random_case(rng, 3)
            theta, dt = np.float64(theta), np.float64(dt)
        copies = [np.array(a, copy=True) for a in (psi, qdot, theta, dt)]
        out1 = est.propagate(psi, qdot, theta, dt)
        for a, c in zip((psi, qdot, theta, dt), copies):
            np.testing.assert_array_equal(a, c)  # inputs not modified
        out2 = est.propagate(psi, qdot, theta, dt)
        np.testing.assert_array_equal(out1, out2)  # bit-identical: no hidden state
        assert not np.shares_memory(out1, psi)  # writing to the result cannot change the input
        out1[...] = -1.0
        np.testing.assert_array_equal(psi, copies[0])
        np.testing.assert_array_equal(est.propagate(psi, qdot, theta, dt), out2)
    assert repr(est) == repr_before


# -- invariants ----------------------------------------------------------------------


def test_zero_velocity_is_identity(name, rng):
    est = estimators.create(name)
    for n in (1, 4, 9):
        psi, _, theta, dt = random_case(rng, n)
        # nothing moves, so nothing may change: 1e-15 allows no more than an ulp of noise
        np.testing.assert_allclose(est.propagate(psi, np.zeros(3), theta, dt), psi, rtol=0, atol=1e-15)
    P, _, T, D = random_batch(rng, 3, 4)
    np.testing.assert_allclose(est.propagate(P, np.zeros((3, 3)), T, D), P, rtol=0, atol=1e-15)


def test_xz_is_invariant_over_a_period(name, rng):
    """x_C is constant for a fixed point, so X z = f x_C is constant."""
    est = estimators.create(name)
    for k in range(20):
        psi, qdot, theta, dt = random_case(rng, (1, 4, 9)[k % 3])
        before = xz_invariant(psi)
        after = xz_invariant(est.propagate(psi, qdot, theta, dt))
        # Reference tier: 1e-9 relative (observed 1.7e-16 exact, 5e-11 casadi, 1.2e-11 scipy);
        # schemes do not conserve it exactly: their own tolerance (observed well inside it:
        # euler 1.9e-2 at dt = 0.2, rk4 2.2e-4, abm4 1.6e-6).
        tol = 1e-9 if name in REFERENCE_TIER or _is_exact_tier(name) else tolerance(name, dt)
        assert rel_err(after, before) <= tol, f"case {k}, dt={dt}"


# -- bad inputs ----------------------------------------------------------------------

_PSI = np.array([0.1, -0.2, 0.3, 0.05, 2.0, 1.5])  # n = 2
_Q = np.array([0.2, 0.3, -0.1])


def _with(index, value, base=_PSI):
    out = np.array(base, copy=True)
    out[index] = value
    return out


BAD_INPUTS = {
    "psi-nan": ((_with(0, np.nan), _Q, 0.1, 0.05), r"\bpsi\b"),
    "psi-inf": ((_with(3, np.inf), _Q, 0.1, 0.05), r"\bpsi\b"),
    "psi-minus-inf-depth": ((_with(5, -np.inf), _Q, 0.1, 0.05), r"\bpsi\b"),
    "z-zero": ((_with(4, 0.0), _Q, 0.1, 0.05), r"\bz\b"),
    "z-negative": ((_with(5, -0.1), _Q, 0.1, 0.05), r"\bz\b"),
    "z-negative-batched": ((np.stack([_PSI, _with(4, -0.1)]), _Q, 0.1, 0.05), r"\bz\b"),
    "psi-shape-(0,)": ((np.zeros(0), _Q, 0.1, 0.05), r"\bpsi\b"),
    "psi-shape-(4,)": ((np.ones(4), _Q, 0.1, 0.05), r"\bpsi\b"),
    "psi-shape-(2,2,3)": ((np.ones((2, 2, 3)), _Q, 0.1, 0.05), r"\bpsi\b"),
    "psi-shape-(0,6)": ((np.ones((0, 6)), _Q, 0.1, 0.05), r"\bpsi\b"),
    "psi-scalar": ((np.float64(1.0), _Q, 0.1, 0.05), r"\bpsi\b"),
    "qdot-shape-(2,)": ((_PSI, np.array([0.1, 0.2]), 0.1, 0.05), r"\bqdot\b"),
    "qdot-shape-(4,)": ((_PSI, np.zeros(4), 0.1, 0.05), r"\bqdot\b"),
    "qdot-shape-(1,3)-single-psi": ((_PSI, _Q[None], 0.1, 0.05), r"\bqdot\b"),
    "qdot-nan": ((_PSI, np.array([0.1, np.nan, 0.0]), 0.1, 0.05), r"\bqdot\b"),
    "qdot-inf": ((_PSI, np.array([np.inf, 0.0, 0.0]), 0.1, 0.05), r"\bqdot\b"),
    "theta-nan": ((_PSI, _Q, np.nan, 0.05), r"\btheta\b"),
    "theta-inf": ((_PSI, _Q, -np.inf, 0.05), r"\btheta\b"),
    "theta-shape-(2,)-single-psi": ((_PSI, _Q, np.zeros(2), 0.05), r"\btheta\b"),
    "dt-zero": ((_PSI, _Q, 0.1, 0.0), r"\bdt\b"),
    "dt-negative": ((_PSI, _Q, 0.1, -0.05), r"\bdt\b"),
    "dt-nan": ((_PSI, _Q, 0.1, np.nan), r"\bdt\b"),
    "dt-inf": ((_PSI, _Q, 0.1, np.inf), r"\bdt\b"),
    "dt-negative-in-batch": ((np.stack([_PSI] * 3), _Q, 0.1, np.array([0.05, -0.05, 0.05])), r"\bdt\b"),
    "batch-theta-(4,)-for-psi-(5,6)": ((np.stack([_PSI] * 5), _Q, np.zeros(4), 0.05), r"\btheta\b"),
    "batch-dt-(4,)-for-psi-(5,6)": ((np.stack([_PSI] * 5), _Q, 0.1, np.full(4, 0.05)), r"\bdt\b"),
    "batch-qdot-(4,3)-for-psi-(5,6)": ((np.stack([_PSI] * 5), np.zeros((4, 3)), 0.1, 0.05), r"\bqdot\b"),
    # numpy reads True as 1: a boolean is refused, not taken as 1 s (or 1 rad, 1 m/s)
    "dt-true": ((_PSI, _Q, 0.1, True), r"^dt must be a number, not a boolean"),
    "dt-numpy-true": ((_PSI, _Q, 0.1, np.True_), r"^dt must be a number, not a boolean"),
    "dt-boolean-array": ((np.stack([_PSI] * 2), _Q, 0.1, np.array([True, True])), r"^dt must be a number, not a boolean"),
    "theta-false": ((_PSI, _Q, False, 0.05), r"^theta must be a number, not a boolean"),
    "qdot-list-with-a-boolean": ((_PSI, [0.2, True, -0.1], 0.1, 0.05), r"^qdot must hold numbers, not booleans"),
    "qdot-boolean-array": ((_PSI, np.array([True, False, False]), 0.1, 0.05), r"^qdot must be a number, not a boolean"),
    "psi-list-with-a-boolean": (([0.1, -0.2, 0.3, 0.05, True, 1.5], _Q, 0.1, 0.05), r"^psi must hold numbers, not booleans"),
    # strings, None, containers and complex numbers are not real numbers (qdot "123" was read as (1, 2, 3))
    "qdot-string": ((_PSI, "123", 0.1, 0.05), r"^qdot must be real numbers, got strings"),
    "qdot-list-of-strings": ((_PSI, ["0.2", "0.3", "-0.1"], 0.1, 0.05), r"^qdot must be real numbers, got strings"),
    "qdot-list-with-a-word": ((_PSI, [0.2, "abc", -0.1], 0.1, 0.05), r"^qdot must be real numbers"),
    "qdot-set": ((_PSI, {0.2, 0.3, -0.1}, 0.1, 0.05), r"^qdot must be real numbers, got \{"),
    "qdot-dict": ((_PSI, {0: 0.2, 1: 0.3, 2: -0.1}, 0.1, 0.05), r"^qdot must be real numbers, got \{"),
    "qdot-none": ((_PSI, None, 0.1, 0.05), r"^qdot must be real numbers, got None"),
    "qdot-scalar": ((_PSI, 5.0, 0.1, 0.05), r"^qdot must have shape \(3,\)"),
    "qdot-complex": ((_PSI, np.array([0.2, 0.3j, -0.1]), 0.1, 0.05), r"^qdot must be real numbers, got complex"),
    "qdot-object-array-with-a-boolean": ((_PSI, np.array([0.2, True, -0.1], dtype=object), 0.1, 0.05), r"^qdot must be real numbers, got True"),
    "theta-string": ((_PSI, _Q, "0.1", 0.05), r"^theta must be real numbers, got strings"),
    "theta-none": ((_PSI, _Q, None, 0.05), r"^theta must be real numbers, got None"),
    "theta-complex": ((_PSI, _Q, 0.1 + 0.0j, 0.05), r"^theta must be real numbers, got complex"),
    "dt-string": ((_PSI, _Q, 0.1, "0.05"), r"^dt must be real numbers, got strings"),
    "dt-none": ((_PSI, _Q, 0.1, None), r"^dt must be real numbers, got None"),
    "psi-strings": ((_PSI.astype(str), _Q, 0.1, 0.05), r"^psi must be real numbers, got strings"),
    "psi-ragged": (([[0.1, -0.2, 2.0], [0.1, 2.0]], _Q, 0.1, 0.05), r"^psi must be real numbers"),
}


def test_other_real_number_types_are_taken_as_their_values(name):
    """Fractions, numpy scalars, 0-d arrays, ints and float32 holding the same values give the same numbers."""
    from fractions import Fraction

    est = estimators.create(name)
    want = est.propagate(_PSI, _Q, 0.125, 0.0625)
    for args in ((_PSI, [Fraction(1, 5), Fraction(3, 10), Fraction(-1, 10)], Fraction(1, 8), Fraction(1, 16)),
                 (_PSI, np.array([0.2, 0.3, -0.1], dtype=object), np.float32(0.125), np.array(0.0625)),
                 (list(_PSI), tuple(_Q), np.int64(0) + 0.125, 0.0625)):
        np.testing.assert_allclose(est.propagate(*args), want, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("case", list(BAD_INPUTS), ids=str)
def test_bad_input_raises_value_error_naming_the_parameter(name, case):
    args, pattern = BAD_INPUTS[case]
    est = estimators.create(name)
    with pytest.raises(ValueError, match=pattern) as info:
        est.propagate(*args)
    assert not isinstance(info.value, DepthCrossingError)  # bad input, not a crossing


# -- depth crossing ------------------------------------------------------------------


@pytest.mark.parametrize("XY", [(0.0, 0.0), (0.3, -0.2)], ids=["on-axis", "off-axis"])
def test_depth_crossing_at_the_end_raises(name, XY, capfd):
    """A point 5 cm ahead, v = 2 m/s for 50 ms: it ends 5 cm behind the camera plane.

    On the optical axis (X = Y = 0) eq. (4) has no 1/z term left and z just goes
    linearly negative; off the axis X and Y blow up as z -> 0, which an integrator
    must report as a crossing too, not as a solver failure.
    """
    _skip_baseline(name)
    psi = np.array([XY[0], XY[1], 0.05])
    qdot = np.array([2.0, 0.0, 0.0])
    # the truth: the point is behind the camera at the end (theta = 0: the camera
    # moves along its optical axis, z(t) = 0.05 - 2 t)
    points = robot.backproject(psi[:2], psi[2:], np.zeros(3), 0.0)
    pose1, theta1 = robot.move(np.zeros(3), 0.0, qdot, 0.05)
    assert robot.camera_coordinates(points, pose1, theta1)[0, 2] == pytest.approx(-0.05, abs=1e-12)
    est = estimators.create(name)
    error = None
    try:
        out = est.propagate(psi, qdot, 0.0, 0.05)
    except DepthCrossingError as exc:
        error = exc
    except Exception as exc:  # noqa: BLE001 - report what was raised instead, briefly
        pytest.fail(f"{name} raised {type(exc).__name__} instead of DepthCrossingError: {str(exc)[-200:]}")
    else:
        pytest.fail(f"{name} returned {out} instead of raising DepthCrossingError")
    finally:
        capfd.readouterr()  # CasADi prints thousands of solver warnings on the way
    assert isinstance(error, ValueError)
    assert list(error.samples) == [0] and list(error.points) == [0]


def test_depth_crossing_reports_the_sample_and_point(name, rng):
    """One sample of a batch crosses (point 2 straight ahead, 5 cm away): indices reported."""
    _skip_baseline(name)
    est = estimators.create(name)
    psi, qdot, theta, dt = random_batch(rng, 3, 3)
    psi[1, [4, 5, 8]] = [0.0, 0.0, 0.05]
    qdot[1], theta[1], dt[1] = (2.0, 0.0, 0.0), 0.0, 0.05
    with pytest.raises(DepthCrossingError) as info:
        est.propagate(psi, qdot, theta, dt)
    assert list(info.value.samples) == [1]
    assert list(info.value.points) == [2]


# A point 5 cm ahead and 5 cm to the left; the camera drives forward at 2 m/s while
# turning left at 20 rad/s (omega = varpi = 10): it passes the point, which goes
# behind the camera plane, then turns far enough that the point is in front again.
INTERIOR_CROSSING = (np.array([0.0, 1.0, 0.05]), np.array([2.0, 10.0, 10.0]), 0.0, 0.2)


def _true_depths(psi, qdot, theta, dt, taus):
    s, z = robot.split_psi(psi)
    points = robot.backproject(s, z, np.zeros(3), theta)
    out = []
    for tau in taus:
        pose, th = robot.move(np.zeros(3), theta, qdot, tau)
        out.append(robot.camera_coordinates(points, pose, th)[:, 2])
    return np.array(out)


def test_interior_crossing_construction_is_right():
    psi, qdot, theta, dt = INTERIOR_CROSSING
    z = _true_depths(psi, qdot, theta, dt, np.linspace(0.0, dt, 201))[:, 0]
    assert z[0] == pytest.approx(0.05, abs=1e-15)
    assert z.min() < -0.1  # well behind the camera plane in between ...
    assert z[-1] > 0.1  # ... and well in front at the end
    # so an end-point-only formula gives a finite, plausible, wrong answer
    end = robot.geometric_flow(psi, qdot, theta, dt)
    assert np.isfinite(end).all() and end[2] > 0.1


# Schemes only see the depth at their stages, so the contract asks this of closed forms.
@pytest.mark.parametrize("name", [n for n in NAMES if _is_exact_tier(n)])
def test_interior_depth_crossing_raises(name):
    psi, qdot, theta, dt = INTERIOR_CROSSING
    est = estimators.create(name)
    with pytest.raises(DepthCrossingError):
        est.propagate(psi, qdot, theta, dt)
    # in a batch, next to samples that are fine
    ok_psi, ok_q = np.array([0.1, 0.1, 2.0]), np.array([0.1, 0.1, 0.1])
    with pytest.raises(DepthCrossingError) as info:
        est.propagate(np.stack([ok_psi, psi, ok_psi]), np.stack([ok_q, qdot, ok_q]), theta, dt)
    assert list(info.value.samples) == [1]
    # a period that stops before the crossing is fine and exact
    z = _true_depths(psi, qdot, theta, dt, np.linspace(0.0, dt, 201))[:, 0]
    t_safe = 0.5 * np.linspace(0.0, dt, 201)[np.argmax(z < 0.0)]
    out = est.propagate(psi, qdot, theta, t_safe)
    assert rel_err(out, robot.geometric_flow(psi, qdot, theta, t_safe)) < 1e-9

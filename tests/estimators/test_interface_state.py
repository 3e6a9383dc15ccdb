"""The stateful layer of the interface: reset, predict, update on EstimatorState."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import estimators
from estimators import EstimatorState, Measurement

from tests.helpers import random_case

NAMES = estimators.names()


@pytest.fixture(params=NAMES)
def est(request):
    return estimators.create(request.param)


def _measure(psi):
    n = psi.size // 3
    return psi[: 2 * n].copy(), psi[2 * n :].copy()


def _full_measurement(psi):
    s, z = _measure(psi)
    return Measurement(s, z=z)


def test_reset_from_measurement_with_depths(est, rng):
    psi, *_ = random_case(rng, 4)
    s, z = _measure(psi)
    state = est.reset(Measurement(s, z=z))
    assert isinstance(state, EstimatorState)
    np.testing.assert_array_equal(state.psi, psi)
    assert state.psi.shape == (12,)
    # z given to reset overrides the measurement's
    state2 = est.reset(Measurement(s, z=np.ones(4)), z=z)
    np.testing.assert_array_equal(state2.psi, psi)
    state3 = est.reset(Measurement(s), z=z)
    np.testing.assert_array_equal(state3.psi, psi)


def test_reset_without_depth_raises(est, rng):
    psi, *_ = random_case(rng, 3)
    s, _ = _measure(psi)
    with pytest.raises(ValueError, match=r"\bz\b"):
        est.reset(Measurement(s))


def test_reset_checks_the_state(est, rng):
    psi, *_ = random_case(rng, 3)
    s, z = _measure(psi)
    z[1] = -0.5
    with pytest.raises(ValueError, match=r"\bz\b"):
        est.reset(Measurement(s, z=z))
    s[0] = np.nan
    with pytest.raises(ValueError, match=r"\bpsi\b"):
        est.reset(Measurement(s, z=np.ones(3)))


def test_predict_equals_propagate(est, rng):
    psi, qdot, theta, dt = random_case(rng, 4)
    s, z = _measure(psi)
    state = est.reset(Measurement(s, z=z))
    new = est.predict(state, qdot, theta, dt)
    np.testing.assert_array_equal(state.psi, psi)  # the old state is untouched
    if type(est).provides_covariance:
        # a filter propagates its covariance too (and may keep memory); its mean is checked in test_ekf.py
        assert new.cov is not None and new.cov.shape == (psi.size, psi.size) and state.cov is not new.cov
        return
    np.testing.assert_array_equal(new.psi, est.propagate(psi, qdot, theta, dt))
    assert new.cov is state.cov and dict(new.memory) == dict(state.memory)


def test_update_replaces_only_the_visible_points(est, rng):
    if type(est).provides_covariance:
        pytest.skip("filters blend the measurement with the prediction")
    n = 5
    psi, qdot, theta, dt = random_case(rng, n)
    state = est.predict(est.reset(_full_measurement(psi)), qdot, theta, dt)
    before = state.psi.copy()
    s_meas = np.random.default_rng(3).uniform(-0.5, 0.5, 2 * n)
    visible = np.array([True, False, True, False, False])
    new = est.update(state, Measurement(s_meas, visible=visible))
    want = before.copy()
    for i in np.nonzero(visible)[0]:
        want[2 * i : 2 * i + 2] = s_meas[2 * i : 2 * i + 2]
    np.testing.assert_array_equal(new.psi, want)  # depths kept: the camera does not measure them
    np.testing.assert_array_equal(state.psi, before)  # the old state is untouched
    # with depths, visible points take those too
    z_meas = np.full(n, 7.0)
    new2 = est.update(state, Measurement(s_meas, visible=visible, z=z_meas))
    want[2 * n :][visible] = 7.0
    np.testing.assert_array_equal(new2.psi, want)
    # all visible (visible=None) replaces every feature
    new3 = est.update(state, Measurement(s_meas))
    np.testing.assert_array_equal(new3.psi, np.concatenate([s_meas, before[2 * n :]]))
    # none visible leaves the state as it was
    new4 = est.update(state, Measurement(s_meas, visible=np.zeros(n, dtype=bool)))
    np.testing.assert_array_equal(new4.psi, before)


def test_update_rejects_a_visibility_mask_of_the_wrong_shape(est, rng):
    psi, *_ = random_case(rng, 3)
    state = est.reset(_full_measurement(psi))
    with pytest.raises(ValueError, match="visible"):
        est.update(state, Measurement(psi[:6], visible=np.ones(2, dtype=bool)))


def test_state_and_measurement_are_frozen():
    state = EstimatorState(psi=np.array([0.0, 0.0, 1.0]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.psi = np.zeros(3)
    replaced = state.replace(cov=np.eye(3))
    assert state.cov is None and replaced.cov.shape == (3, 3)
    m = Measurement(np.zeros(4))
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.z = np.ones(2)
    np.testing.assert_array_equal(m.visible_mask(), [True, True])


def test_a_loss_of_image_sequence(est, rng):
    """Measure, lose the image for 5 periods (predict), see part of it again (update)."""
    if type(est).provides_covariance:
        pytest.skip("filters blend the measurement with the prediction (tested in test_ekf.py)")
    psi, qdot, theta, dt = random_case(rng, 3)
    state = est.reset(_full_measurement(psi))
    truth = psi
    for k in range(5):
        state = est.predict(state, qdot, theta + qdot[2] * k * dt, dt)
        truth = estimators.create("exact").propagate(truth, qdot, theta + qdot[2] * k * dt, dt)
    visible = np.array([True, False, True])
    state = est.update(state, Measurement(truth[:6], visible=visible))
    np.testing.assert_array_equal(state.psi[[0, 1, 4, 5]], truth[[0, 1, 4, 5]])

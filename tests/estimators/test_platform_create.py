"""estimators.create(name, platform=..., features=...): the generic estimator for another pair than the paper's,
the registered ones (numbers unchanged) for the paper's pair, and clear errors naming the parameter."""

from __future__ import annotations

import numpy as np
import pytest

import estimators
from estimators.exact import ExactEstimator
from estimators.platform_flows import PlatformEstimator, screw_flow
from robot import platforms
from robot.features import Points
from robot.platforms import Platform
from robot.platforms.base import InputLimits


def _points_state(rng, n=4):
    return np.concatenate([rng.uniform(-0.3, 0.3, 2 * n), rng.uniform(1.5, 3.0, n)])


def test_rk4_on_the_free_camera_is_the_platform_estimators_rk4(rng):
    psi, u = _points_state(rng), rng.uniform(-0.3, 0.3, 6)
    est = estimators.create("rk4", platform="free-camera", substeps=3)
    assert isinstance(est, PlatformEstimator) and est.properties()["platform"] == "free-camera"
    ref = PlatformEstimator("free-camera", "points", method="rk4", substeps=3)
    np.testing.assert_array_equal(est.propagate(psi, u, None, 0.05), ref.propagate(psi, u, None, 0.05))
    euler = estimators.create("euler", platform="free-camera")
    np.testing.assert_array_equal(euler.propagate(psi, u, None, 0.05),
                                  PlatformEstimator("free-camera", method="euler").propagate(psi, u, None, 0.05))


def test_exact_on_the_free_camera_is_the_screw_flow(rng):
    psi, u = _points_state(rng), rng.uniform(-0.3, 0.3, 6)
    est = estimators.create("exact", platform="free-camera")
    assert est.properties()["exact"]
    want = screw_flow(Points(), psi[None], u[None], np.array([0.1]))[0]
    np.testing.assert_allclose(est.propagate(psi, u, None, 0.1), want, rtol=0, atol=1e-15)
    scipy = estimators.create("scipy", platform="free-camera")
    np.testing.assert_allclose(scipy.propagate(psi, u, None, 0.1), want, rtol=0, atol=1e-9)


def test_the_paper_pair_builds_the_registered_estimators():
    for options in ({}, {"platform": "cart-pan"}, {"features": "points"}, {"platform": "cart-pan", "features": "points"}):
        assert type(estimators.create("exact", **options)) is ExactEstimator
        assert type(estimators.create("ekf", **options)) is type(estimators.create("ekf"))
    lines = estimators.create("exact", platform="cart-pan", features="lines")
    assert isinstance(lines, PlatformEstimator) and lines.properties()["features"] == "lines"


def test_hold_last_keeps_the_state(rng):
    psi = _points_state(rng)
    est = estimators.create("hold-last", platform="cart-fixed")
    out = est.propagate(psi, [0.2, 0.1], None, 0.1)
    np.testing.assert_array_equal(out, psi)
    assert out is not psi and est.properties()["baseline"] and est.properties()["name"] == "hold-last"


class _TwistOnly(Platform):
    """A platform that gives only its twist: no closed form."""

    name = "twist-only"
    inputs = ("v_z [m/s]",)

    @property
    def limits(self):
        return InputLimits.symmetric([1.0])

    def _camera_twist(self, u, q):
        return np.concatenate([np.zeros(u.shape[:-1] + (2,)), u, np.zeros(u.shape[:-1] + (3,))], axis=-1)

    def _advance(self, q, u, dt):
        return q


def test_bad_pairs_raise_naming_the_parameter():
    with pytest.raises(ValueError, match="platform") as info:
        estimators.create("ekf", platform="free-camera")
    assert "rk4" in str(info.value) and "exact" in str(info.value)
    with pytest.raises(ValueError, match="platform"):
        estimators.create("exact", platform=_TwistOnly())
    with pytest.raises(ValueError, match="unknown platform"):
        estimators.create("rk4", platform="no-such-robot")
    with pytest.raises(ValueError, match="features"):
        estimators.create("rk4", platform="free-camera", features="circles")
    platforms.register("twist-only", _TwistOnly)
    try:
        est = estimators.create("rk4", platform="twist-only", substeps=2)
        assert est.propagate([0.1, 0.2, 2.0], [0.5], None, 0.1)[2] == pytest.approx(1.95)
    finally:
        platforms.unregister("twist-only")

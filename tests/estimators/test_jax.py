"""exact-jax, its sensitivities and the first-order error band (issue: JAX)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import estimators
from experiments.sim import scenario as scenarios
from experiments.studies import sensitivity as sens
from experiments.studies.cases import random_cases, singular_cases
from experiments.sim.open_loop import ErrorSources, synthetic_motion
from robot.sim.encoders import EncoderModel

jax = pytest.importorskip("jax")


def test_agrees_with_exact_everywhere():
    """Same closed form, two array libraries: 1e-12 (observed 8.9e-16), singular inputs included."""
    ej, e = estimators.create("exact-jax"), estimators.create("exact")
    cases = random_cases(3, 60) + singular_cases(4) + random_cases(5, 20, n=1, dt=0.2)
    for c in cases:
        a, b = ej.propagate(c.psi, c.qdot, c.theta, c.dt), e.propagate(c.psi, c.qdot, c.theta, c.dt)
        assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(b))), c.label
    P = np.array([c.psi for c in cases[:40]])
    Q = np.array([c.qdot for c in cases[:40]])
    T = np.array([c.theta for c in cases[:40]])
    np.testing.assert_allclose(ej.propagate(P, Q, T, 0.05), e.propagate(P, Q, T, 0.05), rtol=0, atol=1e-12)


def test_float64_is_scoped_not_global():
    """Using exact-jax leaves JAX's global x64 flag as the user had it (off by default)."""
    code = (
        "import jax, numpy as np, estimators\n"
        "e = estimators.create('exact-jax')\n"
        "out = e.propagate(np.array([0.1, 0.2, 2.0]), np.array([0.3, 0.1, 0.0]), 0.0, 0.05)\n"
        "assert out.dtype == np.float64\n"
        "import jax.numpy as jnp\n"
        "print(jax.config.jax_enable_x64, jnp.ones(1).dtype)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "float32"]


def test_importing_estimators_does_not_import_jax():
    code = "import sys, estimators; estimators.names(); print('jax' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"


@pytest.fixture(scope="module")
def setting():
    sc = scenarios.load("paper-sim")
    motion = synthetic_motion(sc.sample_period, 3.0, sc.start_pose, sc.start_pan)
    return sc, motion, sens.jacobians(sc, motion)


def _numpy_rollout(sc, motion, thetas, psi0=None, qdot=None, dts=None, cal=None):
    """The reconstruction with the numpy `exact` estimator: an independent implementation to difference."""
    g = sc.geometry
    cal = np.array([g.Dx, g.Cx, g.Cy, sc.f]) if cal is None else cal
    est = estimators.create("exact", Dx=cal[0], Cx=cal[1], Cy=cal[2], f=cal[3])
    psi = sens.true_trajectory(sc, motion)[0] if psi0 is None else psi0
    qdot = motion.qdot if qdot is None else qdot
    dts = np.full(len(qdot), motion.T) if dts is None else dts
    out = []
    for k in range(len(qdot)):
        psi = est.propagate(psi, qdot[k], thetas[k], dts[k])
        out.append(psi)
    return np.array(out)


def test_rollout_is_the_truth(setting):
    sc, motion, J = setting
    _, _, truth = sens.true_trajectory(sc, motion)
    assert np.max(np.abs(J.trajectory - truth)) < 1e-12  # exact flow, exact motion: round-off


def test_sensitivities_match_finite_differences(setting):
    """Central differences (h = 1e-6) of the numpy rollout: agreement to 1e-6 relative (FD error ~h^2 and 1e-16/h)."""
    sc, motion, J = setting
    psi0, thetas, _ = sens.true_trajectory(sc, motion)
    h = 1e-6

    def check(fd, jac):
        assert np.max(np.abs(fd - jac)) <= 1e-6 * np.max(np.abs(fd))

    for i in (0, 5, 2 * sc.landmark.n + 3):  # an X, a Y and a z at loss onset
        a, b = psi0.copy(), psi0.copy()
        a[i] += h
        b[i] -= h
        check((_numpy_rollout(sc, motion, thetas, psi0=a) - _numpy_rollout(sc, motion, thetas, psi0=b)) / (2 * h), J.psi[:, :, i])
    for k, c in ((0, 0), (20, 1), (41, 2)):  # per-step velocity noise
        a, b = motion.qdot.copy(), motion.qdot.copy()
        a[k, c] += h
        b[k, c] -= h
        check((_numpy_rollout(sc, motion, thetas, qdot=a) - _numpy_rollout(sc, motion, thetas, qdot=b)) / (2 * h), J.qdot[:, :, k, c])
    for c in range(3):  # a velocity bias on every step
        a, b = motion.qdot.copy(), motion.qdot.copy()
        a[:, c] += h
        b[:, c] -= h
        check((_numpy_rollout(sc, motion, thetas, qdot=a) - _numpy_rollout(sc, motion, thetas, qdot=b)) / (2 * h), J.bias[:, :, c])
    m = len(motion.qdot)
    check((_numpy_rollout(sc, motion, thetas, dts=np.full(m, motion.T + h))
           - _numpy_rollout(sc, motion, thetas, dts=np.full(m, motion.T - h))) / (2 * h), J.sample_period)
    cal = np.array([sc.geometry.Dx, sc.geometry.Cx, sc.geometry.Cy, sc.f])
    for j in range(4):
        a, b = cal.copy(), cal.copy()
        a[j] += h
        b[j] -= h
        check((_numpy_rollout(sc, motion, thetas, cal=a) - _numpy_rollout(sc, motion, thetas, cal=b)) / (2 * h), J.calibration[:, :, j])


def test_first_order_band_matches_monte_carlo(setting):
    """Small noise: predicted RMS of ||s - s~|| within [0.8, 1.25] of a seeded Monte Carlo at every step.

    150 draws give a relative standard error of the measured RMS of about 1/sqrt(2 * 150) = 6 %,
    so the band allows about 3.5 standard errors (observed ratios 0.92 to 1.07 with 200 draws).
    """
    sc, motion, _ = setting
    src = ErrorSources(feature_noise_px=0.05, encoders=EncoderModel(velocity_noise_std=(5e-4, 5e-4, 5e-4)),
                       sample_period_jitter=5e-4)
    pred, measured = sens.validate_against_monte_carlo(sc, motion, src, draws=150, seed=1)
    ratio = pred / measured
    assert 0.8 <= ratio.min() and ratio.max() <= 1.25, (ratio.min(), ratio.max())


def test_sensitivity_command(tmp_path):
    from experiments import cli
    assert cli.main(["sensitivity", "--scenario", "exp-like", "--quick", "--out", str(tmp_path)]) == 0
    for name in ("sensitivity.json", "sensitivity.csv", "sensitivity.png", "sensitivity.pdf"):
        assert (tmp_path / name).is_file()


def test_single_sample_path_and_its_fallback():
    """One sample goes through the jitted one-array kernel; a sample its screen cannot clear takes the array
    path, which reports the crossing as exact does."""
    from estimators import DepthCrossingError
    from estimators.exact_jax import single_kernel

    ej, e = estimators.create("exact-jax"), estimators.create("exact")
    for c in random_cases(8, 10) + singular_cases(9):
        # same closed form, two array libraries: 1e-12 (observed ~1e-15)
        np.testing.assert_allclose(ej.propagate(c.psi, c.qdot, c.theta, c.dt), e.propagate(c.psi, c.qdot, c.theta, c.dt),
                                   rtol=0, atol=1e-12, err_msg=c.label)
    assert single_kernel.cache_info().currsize == 1
    psi, qdot = np.array([0.1, 0.0, 0.06]), np.array([2.0, 0.0, 0.0])  # z falls by 0.1 m in 0.05 s
    with pytest.raises(DepthCrossingError, match="point 0"):
        ej.propagate(psi, qdot, 0.0, 0.05)


def test_huge_batches_go_in_slices(monkeypatch):
    """Batches beyond SLICE are cut into slices (and a remainder); the result is that of one call."""
    import estimators.exact_jax as ejm

    rng = np.random.default_rng(2)
    cases = random_cases(2, 25)
    P, Q = np.array([c.psi for c in cases]), np.array([c.qdot for c in cases])
    T = rng.uniform(-1, 1, len(cases))
    whole = estimators.create("exact-jax").propagate(P, Q, T, 0.05)
    monkeypatch.setattr(ejm, "SLICE", 10)
    np.testing.assert_array_equal(estimators.create("exact-jax").propagate(P, Q, T, 0.05), whole)

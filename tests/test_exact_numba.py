"""exact-numba, the compiled loop (optional extra ``visloss[fast]``): the same numbers and checks as ``exact``.

Skipped where numba is not installed; the registry's behaviour without it is tested in a subprocess
that hides numba, so it runs everywhere.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import estimators
from estimators import DepthCrossingError
from experiments.studies.cases import random_cases, singular_cases

from helpers import random_batch

#: |exact-numba - exact|: the same operations in the same order, so round-off alike; 1e-15 absolute
#: (the issue's bound) on features of O(1) and depths up to 4 m (observed: 0, bit for bit).
ATOL = 1e-15


def test_registry_without_numba():
    """Without numba, exact-numba is not listed; asking for it names the extra to install."""
    code = textwrap.dedent(
        """
        import sys
        sys.modules["numba"] = None  # as if not installed
        import estimators
        assert "exact-numba" not in estimators.names(), estimators.names()
        assert "exact" in estimators.names()
        try:
            estimators.create("exact-numba")
        except ValueError as exc:
            print(exc)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'estimator \'exact-numba\' needs numba, which is not installed: pip install "visloss[fast]"'


numba = pytest.importorskip("numba")


def test_registered_with_numba():
    assert "exact-numba" in estimators.names()
    props = estimators.spec("exact-numba").properties
    assert props["exact"] and props["batched"] and props["order"] is None


def test_agrees_with_exact(rng):
    """Random and singular inputs, one sample and batches on both sides of SERIAL_BELOW (threaded loop)."""
    from estimators.exact_numba import SERIAL_BELOW

    fast, ref = estimators.create("exact-numba"), estimators.create("exact")
    for c in random_cases(3, 40) + singular_cases(4) + random_cases(5, 20, n=1, dt=0.2):
        np.testing.assert_allclose(fast.propagate(c.psi, c.qdot, c.theta, c.dt), ref.propagate(c.psi, c.qdot, c.theta, c.dt),
                                   rtol=0, atol=ATOL, err_msg=c.label)
    for B in (3, SERIAL_BELOW + 7, 5000):
        psi, qdot, theta, dt = random_batch(rng, B, 9)
        np.testing.assert_allclose(fast.propagate(psi, qdot, theta, dt), ref.propagate(psi, qdot, theta, dt), rtol=0, atol=ATOL)
        # broadcast inputs: one qdot, one theta and one dt for every sample
        np.testing.assert_allclose(fast.propagate(psi, qdot[0], theta[0], dt[0]), ref.propagate(psi, qdot[0], theta[0], dt[0]),
                                   rtol=0, atol=ATOL)


@pytest.mark.parametrize("B", [1, 2000])
def test_depth_crossing_reported_like_exact(B):
    """A point driven through the camera plane within the period: the same error, samples and points as exact."""
    rng = np.random.default_rng(7)
    psi = np.tile(np.array([0.1, 0.0, 0.3, 0.1, 0.05, 2.0]), (B, 1))
    psi[:, 4:] += rng.uniform(0, 0.01, (B, 2))
    qdot = np.array([2.0, 0.0, 0.0])  # straight at the landmark: z falls by 0.1 m in 0.05 s
    errors = []
    for name in ("exact", "exact-numba"):
        with pytest.raises(DepthCrossingError) as info:
            estimators.create(name).propagate(psi, qdot, 0.0, 0.05)
        errors.append(info.value)
    assert str(errors[1]) == str(errors[0])
    np.testing.assert_array_equal(errors[1].samples, errors[0].samples)
    np.testing.assert_array_equal(errors[1].points, errors[0].points)
    assert errors[1].samples.size == B  # every sample's first point crosses


def test_overflow_is_an_error_not_an_inf():
    est = estimators.create("exact-numba")
    psi, qdot = np.array([1e308, 0.1, 2.0]), np.array([0.3, 0.5, 0.2])
    with pytest.raises(ValueError, match=r"overflowed.*psi\[0\]"):
        est.propagate(psi[None], qdot[None], np.array([0.1]), np.array([0.05]))
    with pytest.raises(ValueError, match=r"overflowed.*psi\[0\]"):
        est.propagate(psi, qdot, 0.1, 0.05)

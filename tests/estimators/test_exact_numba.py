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

from tests.helpers import random_batch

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
    caps = estimators.spec("exact-numba").capabilities
    assert caps.exact and caps.batched and caps.order is None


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


def test_threaded_loop_builds_as_a_parallel_loop():
    """The threaded build must compile as a parfor: a loop numba cannot parallelize fails here, where the
    cached build would only run serially (a type unification once made it 2x slower on 2 cores, unseen)."""
    from estimators.exact_numba import _loop_serial, _loop_threads

    # numba caches by function name and line: one function built both ways would share one cache entry
    assert _loop_threads.py_func.__code__ is not _loop_serial.py_func.__code__
    fresh = numba.njit(parallel=True, error_model="numpy")(_loop_threads.py_func)  # no cache: compiled here
    psi, qdot, theta, dt = random_batch(np.random.default_rng(3), 16, 9)
    out, flags = np.empty_like(psi), np.empty(16, dtype=np.uint8)
    g = estimators.create("exact").geometry
    fresh(psi, qdot, theta, np.atleast_1d(dt), g.Dx, g.Cx, g.Cy, 1.0, out, flags)
    diagnostics = fresh.overloads[fresh.signatures[0]].metadata["parfor_diagnostics"]
    assert len(diagnostics.initial_parfors) == 1
    np.testing.assert_array_equal(out, estimators.create("exact").propagate(psi, qdot, theta, dt))


def test_single_sample_path_is_exact_bit_for_bit_and_returns_a_fresh_array(rng):
    fast, ref = estimators.create("exact-numba"), estimators.create("exact")
    for c in random_cases(11, 30) + singular_cases(12):
        psi = np.ascontiguousarray(c.psi, dtype=float)
        qdot = np.ascontiguousarray(c.qdot, dtype=float)
        out = fast.propagate(psi, qdot, float(c.theta), float(c.dt))
        np.testing.assert_array_equal(out, ref.propagate(psi, qdot, float(c.theta), float(c.dt)), err_msg=c.label)
        assert out.flags.writeable and not np.shares_memory(out, psi)


@pytest.mark.parametrize(
    "change",
    [
        {"psi": lambda p: np.where(np.arange(p.size) == 3, np.nan, p)},
        {"psi": lambda p: np.where(np.arange(p.size) == p.size - 1, -0.5, p)},
        {"psi": lambda p: np.where(np.arange(p.size) == 0, np.inf, p)},
        {"qdot": lambda q: np.array([q[0], np.nan, q[2]])},
        {"dt": lambda t: 0.0},
        {"dt": lambda t: -0.05},
        {"theta": lambda t: np.inf},
    ],
    ids=["nan-feature", "negative-depth", "inf-feature", "nan-omega", "zero-dt", "negative-dt", "inf-theta"],
)
def test_single_sample_path_refuses_what_exact_refuses(change):
    """The compiled single path folds the input checks in: a bad sample gets exact's error, word for word."""
    psi, qdot, theta, dt = random_cases(13, 1)[0].psi, np.array([0.3, 0.4, -0.2]), 0.3, 0.05
    args = {"psi": np.array(psi, dtype=float), "qdot": qdot, "theta": theta, "dt": dt}
    (key, fn), = change.items()
    args[key] = fn(args[key])
    messages = []
    for name in ("exact", "exact-numba"):
        with pytest.raises(ValueError) as info:
            estimators.create(name).propagate(**args)
        messages.append(str(info.value))
    assert messages[1] == messages[0]


def test_single_sample_path_takes_other_layouts_through_the_array_path():
    """A strided view, float32, a list or an integer theta: not the compiled signature, same numbers."""
    fast, ref = estimators.create("exact-numba"), estimators.create("exact")
    c = random_cases(14, 1)[0]
    wide = np.repeat(np.asarray(c.psi, dtype=float), 2)[::2]
    for psi, theta in ((wide, 0.3), (np.asarray(c.psi, dtype=np.float32), 0.3), (list(c.psi), 0), (c.psi, np.float64(0.3))):
        np.testing.assert_array_equal(fast.propagate(psi, c.qdot, theta, 0.05), ref.propagate(psi, c.qdot, theta, 0.05))


@pytest.mark.parametrize("B", [4, 3000])
@pytest.mark.parametrize("entry, value", [((2, 5), np.nan), ((1, 0), -np.inf), ((3, 20), 0.0), ((0, 26), -1.0)])
def test_batch_inputs_checked_in_the_loop_give_exacts_errors(B, entry, value):
    """The loop tests psi's entries (propagate skips its own pass): the same error, word for word, as exact."""
    psi, qdot, theta, dt = random_batch(np.random.default_rng(5), B, 9)
    psi[entry] = value
    messages = []
    for name in ("exact", "exact-numba"):
        with pytest.raises(ValueError) as info:
            estimators.create(name).propagate(psi, qdot, theta, dt)
        messages.append(str(info.value))
    assert messages[1] == messages[0]
    assert "psi" in messages[0] or "depth z" in messages[0]


def test_the_compiled_single_path_is_taken_and_read_only_inputs_are_not_refused(monkeypatch):
    """A well-formed sample goes through the compiled kernel (else the tests above would pass on exact's
    path alone); read-only arrays (np.broadcast_to, pyarrow's zero-copy views) take the checked path."""
    from estimators import exact_numba

    calls = []
    kernel = exact_numba._flow_single
    monkeypatch.setattr(exact_numba, "_flow_single", lambda *a: calls.append(1) or kernel(*a))
    fast, ref = estimators.create("exact-numba"), estimators.create("exact")
    c = random_cases(15, 1)[0]
    psi, qdot = np.array(c.psi, dtype=float), np.array([0.3, 0.4, -0.2])
    np.testing.assert_array_equal(fast.propagate(psi, qdot, 0.3, 0.05), ref.propagate(psi, qdot, 0.3, 0.05))
    assert len(calls) == 1
    frozen_psi, frozen_qdot = psi.copy(), qdot.copy()
    frozen_psi.flags.writeable = frozen_qdot.flags.writeable = False
    for p, q in ((frozen_psi, qdot), (psi, frozen_qdot), (np.broadcast_to(psi, (4, psi.size)), qdot)):
        np.testing.assert_array_equal(fast.propagate(p, q, 0.3, 0.05), ref.propagate(p, q, 0.3, 0.05))
    assert len(calls) == 1  # the read-only ones did not reach the kernel


@pytest.mark.parametrize("other", [{"qdot": np.array([0.3, np.nan, 0.1])}, {"dt": -1.0}, {"theta": np.inf},
                                   {"qdot": np.zeros((3, 3))}])
def test_a_bad_psi_is_reported_before_the_other_arguments(other):
    """With psi's entries tested in the loop, a batch bad in psi and in another argument still gets exact's
    error, which names psi first."""
    psi, qdot, theta, dt = random_batch(np.random.default_rng(6), 5, 9)
    psi[1, 2] = np.nan
    args = {"psi": psi, "qdot": qdot, "theta": theta, "dt": dt} | other
    messages = []
    for name in ("exact", "exact-numba"):
        with pytest.raises(ValueError) as info:
            estimators.create(name).propagate(**args)
        messages.append(str(info.value))
    assert messages[1] == messages[0] == "psi must be finite, got psi[1, 2] = nan"


def test_a_big_batch_starts_numbas_threads_in_a_fresh_process():
    """The threaded loop as loaded from numba's cache (what users run) must start the thread pool; the
    serial build, which the cache once served in its place, starts none. A fresh process, so that no
    earlier parallel call in this one has started it."""
    code = textwrap.dedent(
        """
        import numba, numpy as np, estimators
        from estimators.exact_numba import SERIAL_BELOW
        est = estimators.create("exact-numba")
        rng = np.random.default_rng(0)
        def batch(B):
            psi = np.concatenate([rng.normal(0, 0.2, (B, 18)), rng.uniform(2, 4, (B, 9))], axis=1)
            return psi, rng.uniform(-0.3, 0.3, (B, 3)), rng.uniform(-1, 1, B)
        est.propagate(*batch(SERIAL_BELOW - 1), 0.05)
        try:
            print("small:", numba.threading_layer())
        except ValueError:
            print("small: no threads")
        est.propagate(*batch(SERIAL_BELOW), 0.05)
        print("big:", numba.threading_layer())
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    small, big = out.stdout.strip().splitlines()
    assert small == "small: no threads" and big.startswith("big: ") and big != "big: "

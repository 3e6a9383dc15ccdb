"""Guards of the exact estimator and the EKF, on cases built by hand with independent references.

Exact estimator (``estimators/exact.py``): a depth that goes below 0 *inside* the period and is
positive again at its end must raise :class:`DepthCrossingError`; the two screens of the module
docstring ("Depth crossing") are tested on both sides of their bound, with the bound written out
here from the docstring and the true depths from rigid motion (plain trigonometry or
:func:`robot.landmark.geometric_depths`, which never uses eq. (4)-(6)).

EKF (``estimators/ekf.py``): the depth clipping after an update, the prior of a depth guess, the
strictness of the option bounds, ``R``, ``Q`` and the inverse-depth mapping, against numpy
written out from the module docstring.

Seeded, fast, not slow: these tests are run against mutants (``tests/mutation.toml``).
"""

from __future__ import annotations

import math
import pickle
import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

import estimators
import estimators.exact as exact_mod
import robot
from estimators import DepthCrossingError, EstimatorState, Measurement
from estimators.base import FastPath
from estimators.exact import exact_flow, exact_flow_single
from robot.geometry import RobotGeometry
from robot.landmark import geometric_depths

from tests.helpers import SEED, rel_err

#: No pan or camera offsets: the camera centre is the pan centre P, so rigid motion is plain trig.
BARE = RobotGeometry(Dx=0.0, Cx=0.0, Cy=0.0)
#: Every length different, none 0 or 1, and f != 1: a swapped, dropped or inverted term shows.
ODD = RobotGeometry(Dx=0.2, Cx=-0.03, Cy=0.04)
ODD_F = 1.5
#: Sub-intervals of the dense check (module docstring of estimators.exact).
K = 64


def _exact(geometry, f=1.0):
    return estimators.create("exact", Dx=geometry.Dx, Cx=geometry.Cx, Cy=geometry.Cy, f=f)


def _psi(X, Y, z):
    X, Y, z = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (X, Y, z))
    return np.concatenate([np.column_stack([X, Y]).ravel(), z])


def _pan_spin_depth(psi, p, taus, g):
    """Depth of point 0 while only the pan turns (v = omega = 0, pan rate p): the camera centre
    C = P + Cx x_P + Cy y_P turns about the fixed pan centre P. In P's frame at t_k the point is
    at (z + Cx, y + Cy) (along x_P, y_P); after tau the axes have turned by p tau."""
    n = psi.size // 3
    z, y = psi[2 * n], psi[1] * psi[2 * n]  # f = 1
    a, b = z + g.Cx, y + g.Cy
    th = p * np.asarray(taus)
    return a * np.cos(th) + b * np.sin(th) - g.Cx


def _drive_past_depth(z0, y0, v, p, taus):
    """BARE geometry, theta_k = 0, omega = 0: the camera moves v tau along its initial optical
    axis while the pan turns by p tau; a point at (z0 ahead, y0 left) has depth
    (z0 - v tau) cos(p tau) + y0 sin(p tau)."""
    taus = np.asarray(taus)
    return (z0 - v * taus) * np.cos(p * taus) + y0 * np.sin(p * taus)


# -- the depth screen: crossings inside the period with both ends positive ---------------------


def test_drive_past_reference_is_rigid_motion():
    """The plain-trig depth of the drive-past case agrees with geometric_depths (no eq. (4)-(6))."""
    z0, y0, v, p, dt = 0.001, 0.1, 0.22, 2.0, 0.35
    taus = np.linspace(0.0, dt, 201)
    got = geometric_depths(_psi(0.3, y0 / z0, z0), np.array([v, 0.0, p]), 0.0, taus, BARE, 1.0)[:, 0]
    np.testing.assert_allclose(got, _drive_past_depth(z0, y0, v, p, taus), rtol=0, atol=1e-15)
    spin = _psi(0.2, 0.3, 1.0)
    got = geometric_depths(spin, np.array([0.0, 0.0, 7.0]), 0.4, taus, ODD, 1.0)[:, 0]
    np.testing.assert_allclose(got, _pan_spin_depth(spin, 7.0, taus, ODD), rtol=0, atol=1e-14)


def test_interior_crossing_with_both_ends_positive_raises():
    """Drive past a point just in front of the camera plane, 0.1 m to the left, while the pan turns
    left: the point goes behind (min depth -1 mm) and is in front again at the end (+6 mm)."""
    z0, y0, v, p, dt = 0.001, 0.1, 0.22, 2.0, 0.35
    taus = np.linspace(0.0, dt, 2001)
    truth = _drive_past_depth(z0, y0, v, p, taus)
    assert truth[0] > 0 and truth[-1] > 5e-3 and truth.min() < -1e-3  # the case is what it says
    est = _exact(BARE)
    psi, qdot = _psi(0.3, y0 / z0, z0), np.array([v, 0.0, p])
    with pytest.raises(DepthCrossingError) as info:
        est.propagate(psi, qdot, 0.0, dt)
    assert list(info.value.samples) == [0] and list(info.value.points) == [0]
    # the same period, stopped before the point goes behind: fine and exact
    t_safe = 0.5 * taus[np.argmax(truth < 0)]
    out = est.propagate(psi, qdot, 0.0, t_safe)
    assert rel_err(out, robot.geometric_flow(psi, qdot, 0.0, t_safe, BARE)) <= 1e-9


def _many_points(rng, n, k, crossing_psi):
    """n points: k is the crossing one, the others safe (far ahead, to the left: the pan turns towards them)."""
    X = rng.uniform(-0.4, 0.4, n)
    Y = rng.uniform(0.05, 0.5, n)
    z = rng.uniform(2.0, 4.0, n)
    X[k], Y[k], z[k] = crossing_psi
    return _psi(X, Y, z)


def test_one_crossing_point_among_many_is_reported():
    """n = 9, only point 4 crosses (inside the period, both ends positive); the others pass the cheap
    screen, so the sample must be flagged because *one* of its points fails it."""
    rng = np.random.default_rng(SEED)
    z0, y0, v, p, dt = 0.001, 0.1, 0.22, 2.0, 0.35
    qdot = np.array([v, 0.0, p])
    psi = _many_points(rng, 9, 4, (0.3, y0 / z0, z0))
    est = _exact(BARE)
    # the other points alone: fine, exact, and cleared by the one-period screen (the float path answers)
    safe = np.delete(psi, [2 * 4, 2 * 4 + 1, 18 + 4])
    assert exact_flow_single(safe, qdot, 0.0, dt, 0.0, 0.0, 0.0, 1.0) is not None
    assert rel_err(est.propagate(safe, qdot, 0.0, dt), robot.geometric_flow(safe, qdot, 0.0, dt, BARE)) <= 1e-9
    truth = geometric_depths(psi, qdot, 0.0, np.linspace(0.0, dt, 2001), BARE, 1.0)
    assert (truth[:, np.arange(9) != 4] > 0.5).all() and truth[:, 4].min() < -1e-3 and truth[-1, 4] > 0
    with pytest.raises(DepthCrossingError) as info:
        est.propagate(psi, qdot, 0.0, dt)
    assert list(info.value.samples) == [0] and list(info.value.points) == [4]
    # in a batch, between two safe samples: the sample and the point are named, in the message too
    batch = np.stack([psi, psi, psi])
    other = _many_points(rng, 9, 4, (0.1, 0.2, 3.0))
    batch[0], batch[2] = other, other
    with pytest.raises(DepthCrossingError, match=r"point 4 \(sample 1\)") as info:
        est.propagate(batch, qdot, 0.0, dt)
    assert list(info.value.samples) == [1] and list(info.value.points) == [4]


@pytest.mark.parametrize("geometry", [BARE, ODD], ids=["bare", "offsets"])
def test_crossing_between_the_dense_samples_raises(geometry):
    """A pan spinning at p with p h = 2 pi (1 - 1e-3) (h = dt / 64): at every one of the 65 instants
    the dense check samples, the point is in front, yet it passes behind the camera on every turn.
    Only the slope bound between samples can see it (plain trig for the truth)."""
    dt = 1.0
    p = 2 * math.pi * (1 - 1e-3) * K / dt
    psi = _psi(0.2, 0.3, 1.0)
    qdot = np.array([0.0, 0.0, p])
    sampled = _pan_spin_depth(psi, p, np.linspace(0.0, dt, K + 1), geometry)
    fine = _pan_spin_depth(psi, p, np.linspace(0.0, dt, 200001), geometry)
    assert sampled.min() > 0.5 and fine.min() < -0.5  # every sample in front, behind in between
    est = _exact(geometry)
    with pytest.raises(DepthCrossingError):
        est.propagate(psi, qdot, 0.4, dt)
    with pytest.raises(DepthCrossingError) as info:  # batched, next to a sample that is fine
        est.propagate(np.stack([_psi(0.1, 0.1, 2.0), psi]), np.stack([np.array([0.1, 0.1, 0.1]), qdot]), 0.4, dt)
    assert list(info.value.samples) == [1] and list(info.value.points) == [0]


# -- the two screens on both sides of their bound ---------------------------------------------


def _doc_slope_bound(psi, qdot, dt, g, f):
    """Per point, the bound ``L`` on ``|dz/dtau|`` of the module docstring of estimators.exact:
    ``|v| + |omega Dx| + |A| (2 |Cy| + |w'_k| + |g| dt)``, ``A = omega + varpi``,
    ``g = v + i omega Dx``, with ``|w'_k| = |(z + Cx) + i (y + Cy)| <= z (1 + |Y| / f) + |Cx| + |Cy|``."""
    n = psi.size // 3
    Y, z = psi[1 : 2 * n : 2], psi[2 * n :]
    v, w, p = (float(x) for x in qdot)
    radius = z * (1.0 + np.abs(Y) / f) + abs(g.Cx) + abs(g.Cy)
    return abs(v) + abs(w) * abs(g.Dx) + abs(w + p) * (2 * abs(g.Cy) + radius + math.hypot(v, w * g.Dx) * dt)


def _true_margins(psi, qdot, theta, dt, g=ODD, f=ODD_F):
    """``(z_k + z(dt) - L dt, min_j (z_j + z_{j+1} - L h), z_j)`` per point, with the true depths
    ``z_j`` at ``j h``, ``h = dt / 64``, from rigid motion (geometric_depths)."""
    z = geometric_depths(psi, np.asarray(qdot, dtype=float), theta, np.linspace(0.0, dt, K + 1), g, f)
    L = _doc_slope_bound(psi, qdot, dt, g, f)
    return z[0] + z[-1] - L * dt, (z[:-1] + z[1:] - L * dt / K).min(axis=0), z


def _tuned(which, case, rel=1e-7):
    """The two states whose margin ``which`` (0: one period, 1: dense) is just above and just below
    0, by the point's depth (found with brentq on the true margins)."""
    X, Y, qdot, theta, dt, bracket = (case[k] for k in ("X", "Y", "qdot", "theta", "dt", "bracket"))
    s0 = brentq(lambda s: _true_margins(_psi(X, Y, s), qdot, theta, dt)[which][0], *bracket, xtol=1e-16, rtol=1e-15)
    above, below = _psi(X, Y, s0 * (1 + rel)), _psi(X, Y, s0 * (1 - rel))
    m_above, m_below = _true_margins(above, qdot, theta, dt)[which][0], _true_margins(below, qdot, theta, dt)[which][0]
    assert m_above > 1e-12 and m_below < -1e-12  # far from round-off on either side
    return above, below


@pytest.fixture
def dense_rows(monkeypatch):
    """The rows each call of the dense check receives (the samples the cheap screen could not clear)."""
    calls = []
    original = exact_mod.check_depth_within_period

    def spy(psi, qdot, theta, dt, Dx, Cx, Cy, f, rows):
        calls.append(np.asarray(rows).tolist())
        return original(psi, qdot, theta, dt, Dx, Cx, Cy, f, rows)

    monkeypatch.setattr(exact_mod, "check_depth_within_period", spy)
    return calls


def test_documented_slope_bound_bounds_the_true_slope():
    """The bound the screens use is a bound: max |dz/dtau| of rigid motion (finite differences of
    geometric_depths) stays below L, on random cases and on the cases tuned below."""
    rng = np.random.default_rng(SEED)
    cases = [(_psi(rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.8, 0.8, 3), rng.uniform(0.2, 3.0, 3)),
              rng.uniform(-1.0, 1.0, 3) * [0.5, 2.0, 2.0], rng.uniform(-1.5, 1.5), float(rng.choice([0.05, 0.3, 1.0])))
             for _ in range(20)]
    cases += [(_psi(c["X"], c["Y"], 0.2), np.array(c["qdot"]), c["theta"], c["dt"]) for c in (WHOLE_CASE, *DENSE_CASES.values())]
    for psi, qdot, theta, dt in cases:
        taus = np.linspace(0.0, dt, 4001)
        z = geometric_depths(psi, qdot, theta, taus, ODD, ODD_F)
        slope = np.abs(np.diff(z, axis=0)).max(axis=0) / (taus[1] - taus[0])
        assert (slope <= _doc_slope_bound(psi, qdot, dt, ODD, ODD_F)).all()


#: A point 7 cm ahead, the camera approaching and turning: z_k + z(dt) - L dt changes sign at that depth.
WHOLE_CASE = dict(X=0.2, Y=0.5, qdot=(0.4, 0.7, -1.9), theta=0.3, dt=0.1, bracket=(0.01, 0.5))


def test_one_period_screen_on_both_sides_of_its_bound(dense_rows):
    """Docstring: ``z_k + z(dt) > L dt`` proves ``z > 0`` over the period; points failing it go to the
    dense check. Just above the bound the float path answers itself and nothing goes to the dense
    check; just below, the float path hands over and exactly that sample is checked densely (and
    cleared: the point stays 2 cm in front). Both answers are the exact flow."""
    case = WHOLE_CASE
    qdot, theta, dt = np.array(case["qdot"]), case["theta"], case["dt"]
    above, below = _tuned(0, case)
    _, dense_below, z_below = _true_margins(below, qdot, theta, dt)
    assert dense_below[0] > 0.01 and z_below.min() > 0.01
    g, f = ODD, ODD_F
    assert exact_flow_single(above, qdot, theta, dt, g.Dx, g.Cx, g.Cy, f) is not None
    assert exact_flow_single(below, qdot, theta, dt, g.Dx, g.Cx, g.Cy, f) is None
    est = _exact(g, f)
    for psi in (above, below):
        assert rel_err(est.propagate(psi, qdot, theta, dt), robot.geometric_flow(psi, qdot, theta, dt, g, f)) <= 1e-9
    assert dense_rows == [[0]]  # only `below`, through the array path
    dense_rows.clear()
    batch = np.stack([above, below, above, below])
    out = est.propagate(batch, qdot, theta, dt)
    assert dense_rows == [[1, 3]]
    assert rel_err(out, robot.geometric_flow(batch, qdot, theta, dt, g, f)) <= 1e-9


#: Cases whose dense margin changes sign at the tuned depth; `worst` is the sub-interval that decides.
DENSE_CASES = {
    # approaching, still turning: the point ends within L h / 2 of the camera plane (last sub-interval)
    "approaching": dict(X=-0.1, Y=0.3, qdot=(0.5, 0.6, -0.2), theta=-0.2, dt=0.3, bracket=(0.05, 1.0), worst=K - 1),
    "approaching-1s": dict(X=-0.1, Y=0.3, qdot=(0.15, 0.2, -0.05), theta=-0.2, dt=1.0, bracket=(0.05, 1.0), worst=K - 1),
    # backing away from a point that starts within L h / 2 of the plane (first sub-interval)
    "receding": dict(X=0.1, Y=-0.4, qdot=(-0.5, 0.3, 0.2), theta=0.1, dt=0.2, bracket=(1e-5, 0.1), worst=0),
}


@pytest.mark.parametrize("case_name", sorted(DENSE_CASES))
def test_dense_check_on_both_sides_of_its_bound(case_name, dense_rows):
    """Docstring: on each of 64 sub-intervals ``z_a + z_b > L h`` clears the point; one it cannot
    clear is reported (it then comes within ``L dt / 128`` of the camera plane). Neither state
    truly crosses; the one just above the bound is propagated exactly, the one just below is
    reported, with its sample and point."""
    case = DENSE_CASES[case_name]
    qdot, theta, dt = np.array(case["qdot"]), case["theta"], case["dt"]
    above, below = _tuned(1, case)
    for psi in (above, below):
        whole, _, z = _true_margins(psi, qdot, theta, dt)
        assert whole[0] < 0  # the cheap screen cannot clear it: the dense check decides
        assert z.min() > 0  # no true crossing
        L = _doc_slope_bound(psi, qdot, dt, ODD, ODD_F)[0]
        assert int(np.argmin(z[:-1, 0] + z[1:, 0] - L * dt / K)) == case["worst"]
    est = _exact(ODD, ODD_F)
    out = est.propagate(above, qdot, theta, dt)
    assert rel_err(out, robot.geometric_flow(above, qdot, theta, dt, ODD, ODD_F)) <= 1e-9
    assert dense_rows == [[0]]
    with pytest.raises(DepthCrossingError) as info:
        est.propagate(below, qdot, theta, dt)
    assert list(info.value.samples) == [0] and list(info.value.points) == [0]
    # batched, both at once and next to a safe sample: only the one below is reported
    with pytest.raises(DepthCrossingError) as info:
        est.propagate(np.stack([above, _psi(0.1, 0.1, 2.0), below]), qdot, theta, dt)
    assert list(info.value.samples) == [2] and list(info.value.points) == [0]


# -- paths and blocks ---------------------------------------------------------------------------


def test_one_sample_takes_the_float_path(monkeypatch):
    """One well-formed sample is answered on Python floats (the array path is never entered),
    including a depth that ends below 1 m, and the answer is the exact flow."""
    def no_array_path(*args, **kwargs):
        raise AssertionError("the array path was taken for one well-formed sample")

    monkeypatch.setattr(exact_mod, "exact_flow", no_array_path)
    rng = np.random.default_rng(SEED)
    est = _exact(ODD, ODD_F)
    cases = [(_psi([0.1, -0.2], [0.2, 0.1], [0.9, 0.5]), np.array([0.3, 0.2, 0.1]), 0.1, 0.05)]
    cases += [(_psi(rng.uniform(-0.5, 0.5, 4), rng.uniform(-0.5, 0.5, 4), rng.uniform(0.8, 4.0, 4)),
               rng.uniform(-0.5, 0.5, 3), rng.uniform(-1, 1), 0.05) for _ in range(5)]
    assert robot.geometric_flow(*cases[0], ODD, ODD_F)[4:].min() < 1.0
    for psi, qdot, theta, dt in cases:
        out = est.propagate(psi, qdot, theta, dt)
        assert rel_err(out, robot.geometric_flow(psi, qdot, theta, dt, ODD, ODD_F)) <= 1e-9


def test_float_path_gives_the_same_bits_for_every_argument_type(monkeypatch):
    """The closed loop's types (float64 arrays, floats) go straight to lists; lists, tuples, ints,
    numpy scalars and other dtypes of the same values go through the screen first. Both branches run
    the same map: the same bits, and neither enters the array path."""
    def no_array_path(*args, **kwargs):
        raise AssertionError("the array path was taken for one well-formed sample")

    monkeypatch.setattr(exact_mod, "exact_flow", no_array_path)
    rng = np.random.default_rng(SEED)
    est = _exact(ODD, ODD_F)
    psi = _psi(rng.uniform(-0.5, 0.5, 9), rng.uniform(-0.5, 0.5, 9), rng.uniform(0.8, 4.0, 9))
    qdot = np.array([0.3, -0.4, 0.25])
    want = est.propagate(psi, qdot, 0.3, 0.05)
    assert rel_err(want, robot.geometric_flow(psi, qdot, 0.3, 0.05, ODD, ODD_F)) <= 1e-9
    variants = [
        (psi, qdot, np.float64(0.3), np.float64(0.05)),
        (psi, qdot.tolist(), 0.3, 0.05),
        (psi, tuple(qdot), 0.3, 0.05),
        (np.repeat(psi, 2)[::2], np.broadcast_to(qdot, (3,)), 0.3, 0.05),  # strided, and a read-only view
        (pickle.loads(pickle.dumps(psi)), pickle.loads(pickle.dumps(qdot)), 0.3, 0.05),  # a float64 dtype, not numpy's own
    ]
    for args in variants:
        assert np.array_equal(est.propagate(*args), want), [type(a) for a in args]
    # float32 qdot and an int period take the screen, with the values they hold
    q32 = np.array([0.5, -0.25, 0.125], dtype=np.float32)  # exact in float32
    assert np.array_equal(est.propagate(psi, q32, 0.3, 1), est.propagate(psi, q32.astype(float), 0.3, 1.0))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_float_path_hands_every_non_finite_entry_to_the_array_path(bad):
    """The float path never answers for a non-finite entry, wherever it is: it hands over, and the
    array path's error names that entry (as for every estimator)."""
    est = _exact(ODD, ODD_F)
    psi = _psi([0.1, -0.2, 0.3], [0.2, 0.1, -0.1], [0.9, 1.5, 2.0])
    qdot, theta, dt = np.array([0.3, 0.2, 0.1]), 0.1, 0.05
    g = est.geometry
    for j in range(psi.size):
        p = psi.copy()
        p[j] = bad
        assert exact_flow_single(p, qdot, theta, dt, g.Dx, g.Cx, g.Cy, est.f) is None
        with pytest.raises(ValueError, match=rf"psi\[{j}\]"):
            est.propagate(p, qdot, theta, dt)
    for j in range(3):
        q = qdot.copy()
        q[j] = bad
        assert exact_flow_single(psi, q, theta, dt, g.Dx, g.Cx, g.Cy, est.f) is None
        with pytest.raises(ValueError, match=rf"qdot\[{j}\]"):
            est.propagate(psi, q, theta, dt)
    for name, args in (("theta", (psi, qdot, bad, dt)), ("dt", (psi, qdot, theta, bad))):
        assert exact_flow_single(*args, g.Dx, g.Cx, g.Cy, est.f) is None
        with pytest.raises(ValueError, match=name):
            est.propagate(*args)
    for z in (0.0, -0.0, -1e-300, -2.0):  # depths at or behind the camera plane, and dt <= 0
        p = psi.copy()
        p[7] = z
        assert exact_flow_single(p, qdot, theta, dt, g.Dx, g.Cx, g.Cy, est.f) is None
    assert exact_flow_single(psi, qdot, theta, 0.0, g.Dx, g.Cx, g.Cy, est.f) is None
    assert exact_flow_single(psi, qdot, theta, -0.05, g.Dx, g.Cx, g.Cy, est.f) is None
    for shape in ((0,), (4,), (8,), (2, 3)):  # not 3n entries, or not one sample
        assert exact_flow_single(np.ones(shape), qdot, theta, dt, g.Dx, g.Cx, g.Cy, est.f) is None
    assert exact_flow_single(psi, qdot[:2], theta, dt, g.Dx, g.Cx, g.Cy, est.f) is None


@pytest.mark.parametrize("shared_inputs", [False, True], ids=["per-sample", "shared"])
def test_batch_across_the_block_boundary(shared_inputs):
    """More samples than one block of the array path (4096): every sample is the exact flow, with
    per-sample inputs and with one qdot, theta, dt for the whole batch."""
    rng = np.random.default_rng(SEED)
    B = exact_mod._CHUNK + 5
    psi = np.column_stack([rng.uniform(-0.5, 0.5, B), rng.uniform(-0.5, 0.5, B), rng.uniform(0.8, 4.0, B)])
    if shared_inputs:
        qdot, theta, dt = np.array([[0.3, -0.4, 0.2]]), np.array([0.3]), np.array([0.05])
    else:
        qdot = rng.uniform(-0.5, 0.5, (B, 3))
        theta, dt = rng.uniform(-1.0, 1.0, B), rng.choice([0.02, 0.05, 0.1], B)
    out = _exact(ODD, ODD_F).propagate(psi, qdot, theta, dt)
    want = robot.geometric_flow(psi, np.broadcast_to(qdot, (B, 3)), np.broadcast_to(theta, (B,)),
                                np.broadcast_to(dt, (B,)), ODD, ODD_F)
    assert rel_err(out, want) <= 1e-9


def test_exact_flow_itself_does_not_warn():
    """exact_flow (also called directly, by the filters) silences its own 0/0, x/0 and overflow: a
    depth that ends exactly at 0 raises DepthCrossingError and an overflowing X a ValueError,
    with warnings as errors."""
    psi = _psi([0.0, 0.1], [0.0, 0.2], [0.05, 0.05])[None]  # both points reach z = 0 exactly at the end
    args = (np.array([[1.0, 0.0, 0.0]]), np.array([0.0]), np.array([0.05]), 0.0, 0.0, 0.0, 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert exact_flow(psi, *args, check_depth=False)[0, 4:].tolist() == [0.0, 0.0]
        with pytest.raises(DepthCrossingError) as info:
            exact_flow(psi, *args)
        assert list(info.value.points) == [0, 1]
        with pytest.raises(ValueError, match="overflowed"):
            exact_flow(np.array([[1e308, 0.1, 2.0]]), np.array([[0.3, 0.5, 0.2]]), np.array([0.1]), np.array([0.05]),
                       0.1, 0.05, 0.02, 1.0)


# -- EKF: the update's depth bounds, the depth-guess prior, option bounds, R, Q, inverse depth --------

#: The default feature noise in units of f: 1 px over PinholeCamera(f=1).pixels_per_unit.
ONE_PX = 1.0 / robot.PinholeCamera(f=1.0).pixels_per_unit


def _written_out_update(psi, cov, idx, values, R, inverse=True):
    """The Kalman update in the filter's coordinates ``phi = (X, Y, 1/z)`` (or ``z``), in numpy:
    ``P_phi = D P D`` with ``D = diag(1, -1/z^2)``, ``K = P H' S^-1``, Joseph-form covariance.
    Returns ``phi``, ``P_phi``, the gain ``K``, ``phi1``, ``P1`` and the NIS."""
    n = psi.size // 3
    z = psi[2 * n :]
    d = np.concatenate([np.ones(2 * n), -1.0 / z**2 if inverse else np.ones(n)])
    phi = np.concatenate([psi[: 2 * n], 1.0 / z if inverse else z])
    P = np.diag(d) @ cov @ np.diag(d)
    H = np.eye(3 * n)[idx]
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    y = values - H @ phi
    IKH = np.eye(3 * n) - K @ H
    return phi, P, K, phi + K @ y, IKH @ P @ IKH.T + K @ R @ K.T, float(y @ np.linalg.solve(S, y))


def _from_phi(phi1, P1, inverse=True):
    """Back to ``(psi, cov)``: ``z = 1/phi_z`` and ``cov = D^-1 P1 D^-1`` with ``D`` at the new ``z``."""
    n = phi1.size // 3
    z = 1.0 / phi1[2 * n :] if inverse else phi1[2 * n :]
    d = np.concatenate([np.ones(2 * n), -1.0 / z**2 if inverse else np.ones(n)])
    return np.concatenate([phi1[: 2 * n], z]), P1 / np.outer(d, d)


#: One point 2 m ahead whose depth error is correlated with its Y error (as after a prediction).
CLIP_PSI = np.array([0.1, 0.05, 2.0])
CLIP_COV = np.array([[1e-4, 2e-5, 0.0], [2e-5, 1e-4, 8e-3], [0.0, 8e-3, 1.0]])
#: Where the update should put the depth coordinate before the bounds [0.5, 20] m apply.
CLIP_TARGETS = {
    "inverse-depth": {"beyond-infinity": -0.1, "beyond-max": 1.0 / 40.0, "inside": 1.0 / 3.0, "below-min": 1.0 / 0.3},
    "depth": {"beyond-infinity": 1e4, "beyond-max": 40.0, "inside": 3.0, "below-min": 0.3},
}


@pytest.mark.parametrize("name", ["ekf", "ukf"])
@pytest.mark.parametrize("parametrization", ["inverse-depth", "depth"])
@pytest.mark.parametrize("target", ["beyond-infinity", "beyond-max", "inside", "below-min"])
def test_update_keeps_the_depth_in_bounds(name, parametrization, target):
    """Docstring: after an update a depth is kept in [min_depth, max_depth]; in inverse depth an
    update that drives 1/z to 0 or below leaves the point at max_depth, with z variance
    z^4 var(1/z). The measured Y is chosen (from the gain written out) to put the depth coordinate
    at the target; the result is the written-out update, clipped in the filter's coordinates."""
    inverse = parametrization == "inverse-depth"
    est = estimators.create(name, min_depth=0.5, max_depth=20.0, parametrization=parametrization)
    R = np.eye(2) * ONE_PX**2
    phi, _, K, _, _, _ = _written_out_update(CLIP_PSI, CLIP_COV, [0, 1], CLIP_PSI[:2], R, inverse)
    dy = (CLIP_TARGETS[parametrization][target] - phi[2]) / K[2, 1]
    meas = CLIP_PSI[:2] + np.array([0.0, dy])
    *_, phi1, P1, nis = _written_out_update(CLIP_PSI, CLIP_COV, [0, 1], meas, R, inverse)
    assert phi1[2] == pytest.approx(CLIP_TARGETS[parametrization][target], rel=1e-9, abs=1e-12)
    lo, hi = (1.0 / 20.0, 1.0 / 0.5) if inverse else (0.5, 20.0)
    phi1[2] = min(max(phi1[2], lo), hi)
    want_psi, want_cov = _from_phi(phi1, P1, inverse)
    got = est.update(EstimatorState(psi=CLIP_PSI, cov=CLIP_COV), Measurement(s=meas))
    expected_z = {"beyond-infinity": 20.0, "beyond-max": 20.0, "inside": 3.0, "below-min": 0.5}[target]
    assert got.psi[2] == pytest.approx(expected_z, rel=1e-9)
    np.testing.assert_allclose(got.psi, want_psi, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got.cov, want_cov, rtol=1e-6, atol=1e-14 * np.abs(want_cov).max())
    np.testing.assert_array_equal(got.cov, got.cov.T)
    assert got.memory.nis == pytest.approx(nis, rel=1e-9)
    assert got.memory.nis_dof == 2 and got.memory.seen is True


@pytest.mark.parametrize("name", ["ekf", "ukf"])
@pytest.mark.parametrize("options", [
    dict(depth_guess=3.0),
    dict(depth_guess=2.0, depth_guess_std=0.7, depth_guess_correlation=0.3),
    dict(depth_guess=4.0, depth_guess_correlation=0.0, feature_noise_px=2.5, pixels_per_unit=300.0),
], ids=["defaults", "std-and-correlation", "uncorrelated"])
def test_depth_guess_prior(name, options):
    """Docstring: without depths the state starts at depth_guess with the covariance
    depth_guess_std^2 (rho 11' + (1 - rho) I) (std half the guess and rho = 0.9 by default), the
    features with (feature_noise_px / pixels_per_unit)^2 I (or Measurement.R); given depths get depth_std^2 I."""
    est = estimators.create(name, **options)
    n, guess = 3, options["depth_guess"]
    std = options.get("depth_guess_std", 0.5 * guess)
    rho = options.get("depth_guess_correlation", 0.9)
    feat = options.get("feature_noise_px", 1.0) / options.get("pixels_per_unit", 1.0 / ONE_PX)
    s = np.array([0.1, -0.2, 0.05, 0.15, -0.1, 0.0])
    state = est.reset(Measurement(s=s))
    np.testing.assert_array_equal(state.psi, np.concatenate([s, np.full(n, guess)]))
    want = np.zeros((3 * n, 3 * n))
    want[: 2 * n, : 2 * n] = feat**2 * np.eye(2 * n)
    want[2 * n :, 2 * n :] = std**2 * (rho * np.ones((n, n)) + (1.0 - rho) * np.eye(n))
    np.testing.assert_allclose(state.cov, want, rtol=1e-14, atol=0)
    R = np.diag(np.arange(1.0, 2 * n + 1)) * 1e-6
    R[0, 1] = R[1, 0] = 5e-7
    given = est.reset(Measurement(s=s, R=R, z=np.array([1.0, 2.0, 3.0])))
    want = np.zeros((3 * n, 3 * n))
    want[: 2 * n, : 2 * n] = R
    want[2 * n :, 2 * n :] = est.depth_std**2 * np.eye(n)
    np.testing.assert_array_equal(given.cov, want)
    np.testing.assert_array_equal(given.psi[2 * n :], [1.0, 2.0, 3.0])
    # depths passed to reset override the measurement's (and the guess)
    override = est.reset(Measurement(s=s, R=R, z=np.array([1.0, 2.0, 3.0])), z=np.array([4.0, 5.0, 6.0]))
    np.testing.assert_array_equal(override.psi[2 * n :], [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(override.cov, want)


_REFUSED = [
    ("min_depth", dict(min_depth=0.0)), ("max_depth", dict(min_depth=0.5, max_depth=0.5)),
    ("max_depth", dict(max_depth=0.0)), ("depth_guess_correlation", dict(depth_guess_correlation=np.nan)),
    ("depth_std", dict(depth_std=0.0)), ("depth_guess", dict(depth_guess=0.0)),
    ("depth_guess_std", dict(depth_guess=2.0, depth_guess_std=0.0)),
    ("depth_guess_correlation", dict(depth_guess_correlation=1.0)),
    ("depth_guess_correlation", dict(depth_guess_correlation=-1e-12)),
    ("feature_noise_px", dict(feature_noise_px=0.0)), ("pixels_per_unit", dict(pixels_per_unit=0.0)),
    ("period_jitter_std", dict(period_jitter_std=-1e-12)), ("delay_fraction", dict(delay_fraction=-1e-12)),
    ("delay_fraction", dict(delay_fraction=1.0)), ("depth_process_rel", dict(depth_process_rel=-1e-12)),
    ("velocity_noise_std", dict(velocity_noise_std=(0.0, -1e-12, 0.0))),
    ("velocity_noise_std", dict(velocity_noise_std=(0.1, 0.1))),
    ("model_velocity_std", dict(model_velocity_std=(np.nan, 0.0, 0.0))),
    ("alpha", dict(alpha=0.0)), ("beta", dict(beta=-1e-12)), ("kappa", dict(kappa=np.nan)),
]


@pytest.mark.parametrize("name, options", _REFUSED, ids=[f"{n}={list(o.values())[-1]}" for n, o in _REFUSED])
def test_option_bounds_refused(name, options):
    """Each bound is where the docstring puts it: exactly at a strict bound is refused, by name."""
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        estimators.create("ukf", **options)


def test_option_bounds_accepted():
    """... and exactly at an inclusive bound (or just inside a strict one) is accepted and kept."""
    est = estimators.create("ukf", period_jitter_std=0.0, delay_fraction=0.0, depth_guess_correlation=0.0,
                            depth_process_rel=0.0, velocity_noise_std=(0.0, 0.0, 0.0), beta=0.0,
                            min_depth=0.5, max_depth=0.5 * (1 + 1e-15), depth_guess=1e-300)
    assert (est.period_jitter_std, est.delay_fraction, est.depth_guess_correlation, est.depth_process_rel,
            est.beta) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert est.velocity_noise_std.tolist() == [0.0, 0.0, 0.0] and est.max_depth > est.min_depth == 0.5
    assert est.depth_guess == 1e-300 and est.depth_guess_std == 0.5e-300
    near = estimators.create("ekf", delay_fraction=1 - 1e-12, depth_guess_correlation=1 - 1e-12)
    assert near.delay_fraction == 1 - 1e-12 and near.depth_guess_correlation == 1 - 1e-12
    assert estimators.create("ekf", min_depth=1e-300, depth_std=1e-300).min_depth == 1e-300
    # the default bounds on a depth after an update: 1 cm and 1 km
    default = estimators.create("ekf")
    assert (default.min_depth, default.max_depth) == (1e-2, 1e3)


@pytest.mark.parametrize("f", [1.0, 1.5])
def test_measurement_noise_written_out(f):
    """R = (feature_noise_px / pixels_per_unit)^2 I, pixels_per_unit by default the camera's for this f."""
    est = estimators.create("ekf", f=f, feature_noise_px=2.5)
    ppu = robot.PinholeCamera(f=f).pixels_per_unit
    assert est.pixels_per_unit == ppu
    np.testing.assert_allclose(est.measurement_noise(5), np.eye(5) * (2.5 / ppu) ** 2, rtol=1e-15, atol=0)
    np.testing.assert_allclose(estimators.create("ekf", feature_noise_px=3.0, pixels_per_unit=250.0).measurement_noise(2),
                               np.eye(2) * (3.0 / 250.0) ** 2, rtol=1e-15, atol=0)


def _geometric_input_jacobians(psi, qdot, theta, dt, g=ODD, f=ODD_F, h=1e-5, hT=1e-6):
    """G = d psi1 / d qdot and g_T = d psi1 / d T by central differences of rigid motion."""
    flow = lambda q, T: robot.geometric_flow(psi, q, theta, T, g, f)  # noqa: E731
    G = np.column_stack([(flow(qdot + h * e, dt) - flow(qdot - h * e, dt)) / (2 * h) for e in np.eye(3)])
    return G, (flow(qdot, dt + hT) - flow(qdot, dt - hT)) / (2 * hT)


@pytest.mark.parametrize("history_length", [0, 1, 3, 6])
def test_process_noise_against_rigid_motion(history_length):
    """Q = G (Sigma_q + Sigma_m + Sigma_d) G' + sigma_T^2 g_T g_T' with G and g_T from rigid motion
    and Sigma_d = max((a slope)^2 - 2 (a sigma_q / j)^2, 0), slope = (qdot - history[0]) / j."""
    sq, sm, sT, a = np.array([0.01, 0.02, 0.03]), np.array([0.004, 0.005, 0.006]), 0.002, 0.3
    est = estimators.create("ekf", Dx=ODD.Dx, Cx=ODD.Cx, Cy=ODD.Cy, f=ODD_F, velocity_noise_std=sq,
                            model_velocity_std=sm, period_jitter_std=sT, delay_fraction=a)
    psi = _psi([0.1, -0.3], [0.2, 0.05], [1.5, 2.5])
    qdot, theta, dt = np.array([0.3, -0.4, 0.6]), 0.2, 0.1
    step = np.array([0.05, -0.001, 0.08])  # a ramp in v and varpi; omega's slope is below its noise
    history = tuple(qdot - step * (history_length - k) for k in range(history_length))
    G, gT = _geometric_input_jacobians(psi, qdot, theta, dt)
    if history_length:
        j = history_length
        delay = np.maximum((a * (qdot - history[0]) / j) ** 2 - 2 * (a * sq / j) ** 2, 0.0)
        assert delay[1] == 0.0 and (delay[[0, 2]] > 0).all()
    else:
        delay = np.zeros(3)
    np.testing.assert_allclose(est.delay_variance(qdot, history), delay, rtol=1e-12, atol=0)
    want = G @ np.diag(sq**2 + sm**2 + delay) @ G.T + sT**2 * np.outer(gT, gT)
    Q = est.process_noise(psi, qdot, theta, dt, qdot_history=history)
    np.testing.assert_allclose(Q, want, rtol=1e-6, atol=1e-8 * np.abs(want).max())
    G_est, gT_est = est.input_jacobians(psi, qdot, theta, dt)
    np.testing.assert_allclose(G_est, G, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(gT_est, gT, rtol=1e-6, atol=1e-8)


def test_period_derivative_for_a_period_shorter_than_its_step():
    """g_T with dt = 1e-7 (the step is then halved to dt / 2, keeping T - h > 0): still d psi1 / d T."""
    est = estimators.create("ekf", Dx=ODD.Dx, Cx=ODD.Cx, Cy=ODD.Cy, f=ODD_F)
    psi, qdot, dt = _psi(0.1, 0.2, 1.5), np.array([0.3, -0.4, 0.6]), 1e-7
    _, gT = est.input_jacobians(psi, qdot, 0.2, dt)
    _, want = _geometric_input_jacobians(psi, qdot, 0.2, dt, hT=2e-8)
    np.testing.assert_allclose(gT, want, rtol=1e-5, atol=1e-6)


def test_predict_remembers_the_last_velocities_and_clears_seen():
    """memory["qdot_history"]: the last DELAY_BASELINE_STEPS = 4 velocities, oldest first; "seen" False."""
    est = estimators.create("ekf")
    s = np.array([0.1, 0.0, -0.1, 0.05])
    state = est.reset(Measurement(s=s, z=np.array([2.0, 2.5])))
    qdots = [np.array([0.1 * k, 0.01 * k, -0.02 * k]) for k in range(1, 7)]
    for k, q in enumerate(qdots):
        state = est.update(state, Measurement(s=state.psi[:4]))
        assert state.memory.seen is True
        state = est.predict(state, q, 0.0, 0.05)
        assert state.memory.seen is False
        np.testing.assert_array_equal(np.array(state.memory.qdot_history), np.array(qdots[max(0, k - 3) : k + 1]))


@pytest.mark.parametrize("parametrization", ["inverse-depth", "depth"])
def test_update_with_partial_visibility_custom_R_and_measured_depths(parametrization):
    """The visible points' features with the matching block of Measurement.R, and their measured
    depths, a depth z with std sigma being 1/z with std sigma / z^2 in inverse depth: against the
    update written out in the filter's coordinates."""
    inverse = parametrization == "inverse-depth"
    est = estimators.create("ekf", parametrization=parametrization, depth_std=0.05)
    psi = _psi([0.1, -0.2, 0.05], [0.0, 0.1, -0.15], [2.0, 2.5, 3.0])
    rng = np.random.default_rng(SEED)
    A = rng.normal(size=(9, 9))
    cov = 1e-3 * (A @ A.T + np.eye(9))
    R = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) * 1e-5
    R[4, 5] = R[5, 4] = 1e-5
    visible = np.array([True, False, True])
    s = psi[:6] + rng.normal(size=6) * 3e-3
    zm = np.array([0.8, np.nan, 2.8])  # a depth below 1 m too
    got = est.update(EstimatorState(psi=psi, cov=cov), Measurement(s=s, visible=visible, z=zm, R=R))
    feat, pts = np.array([0, 1, 4, 5]), np.array([0, 2])
    dz = (0.05 / zm[pts] ** 2) if inverse else np.full(2, 0.05)
    Rm = np.zeros((6, 6))
    Rm[:4, :4], Rm[4:, 4:] = R[np.ix_(feat, feat)], np.diag(dz**2)
    values = np.concatenate([s[feat], 1.0 / zm[pts] if inverse else zm[pts]])
    *_, phi1, P1, nis = _written_out_update(psi, cov, np.concatenate([feat, 6 + pts]), values, Rm, inverse)
    want_psi, want_cov = _from_phi(phi1, P1, inverse)
    np.testing.assert_allclose(got.psi, want_psi, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got.cov, want_cov, rtol=1e-6, atol=1e-12 * np.abs(want_cov).max())
    assert got.memory.nis == pytest.approx(nis, rel=1e-9)
    assert got.memory.nis_dof == 6 and got.memory.seen is False


def test_measured_depths_must_be_positive_for_the_visible_points():
    """A measured depth of 0 or below (or not finite) for a visible point is refused; a hidden point's is never read."""
    est = estimators.create("ekf")
    psi = _psi([0.1, -0.1], [0.0, 0.05], [2.0, 2.5])
    state = EstimatorState(psi=psi, cov=np.eye(6) * 1e-4)
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match=r"depth z must be finite and > 0"):
            est.update(state, Measurement(s=psi[:4], z=np.array([2.0, bad])))
        ok = est.update(state, Measurement(s=psi[:4], z=np.array([2.0, bad]), visible=np.array([True, False])))
        assert np.isfinite(ok.psi).all() and ok.memory.nis_dof == 3


def _merwe_predict(est, psi, cov, qdot, theta, dt, Q, inverse, g=ODD, f=ODD_F):
    """filterpy's Merwe scaled sigma points and unscented transform, written out in numpy, with each
    sigma point moved by rigid motion (geometric_flow) in the filter's coordinates."""
    n3 = psi.size
    n = n3 // 3
    to_phi = lambda p: np.concatenate([p[..., : 2 * n], 1.0 / p[..., 2 * n :] if inverse else p[..., 2 * n :]], axis=-1)  # noqa: E731
    scale = lambda p: np.concatenate([np.ones(2 * n), -1.0 / p[2 * n :] ** 2 if inverse else np.ones(n)])  # noqa: E731
    x, d = to_phi(psi), scale(psi)
    P = cov * np.outer(d, d)
    a, b, k = est.alpha, est.beta, est.kappa
    lam = a**2 * (n3 + k) - n3
    U = np.linalg.cholesky((n3 + lam) * P).T  # filterpy: scipy's upper Cholesky factor, rows as offsets
    sigmas = np.vstack([x, x + U, x - U])
    Wm = np.full(2 * n3 + 1, 0.5 / (n3 + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (n3 + lam)
    Wc[0] = lam / (n3 + lam) + (1.0 - a**2 + b)
    moved = to_phi(robot.geometric_flow(to_phi(sigmas), np.broadcast_to(qdot, (2 * n3 + 1, 3)), theta, dt, g, f))
    mean = Wm @ moved
    psi1 = robot.geometric_flow(psi, qdot, theta, dt, g, f)
    d1 = scale(psi1)
    dev = moved - mean
    P1 = dev.T @ (Wc[:, None] * dev) + Q * np.outer(d1, d1)
    psi_out = to_phi(mean)
    d_out = scale(psi_out)
    return psi_out, P1 / np.outer(d_out, d_out)


@pytest.mark.parametrize("parametrization", ["inverse-depth", "depth"])
def test_ukf_predict_is_the_unscented_transform_written_out(parametrization):
    """UKF predict: Merwe sigma points (alpha, beta, kappa as given) through the exact flow, plus Q
    mapped at the propagated mean; against the transform written out with rigid motion."""
    inverse = parametrization == "inverse-depth"
    est = estimators.create("ukf", Dx=ODD.Dx, Cx=ODD.Cx, Cy=ODD.Cy, f=ODD_F, alpha=0.3, beta=1.0, kappa=0.5,
                            parametrization=parametrization)
    psi = _psi([0.1, -0.2], [0.15, -0.05], [1.5, 2.5])
    rng = np.random.default_rng(SEED)
    A = rng.normal(size=(6, 6))
    cov = 1e-4 * (A @ A.T + np.eye(6))
    qdot, theta, dt = np.array([0.3, -0.4, 0.6]), 0.2, 0.1
    history = (qdot - 0.02,)
    state = EstimatorState(psi=psi, cov=cov, memory={"qdot_history": history, "seen": True})
    Q = est.process_noise(psi, qdot, theta, dt, qdot_history=history, seen=True)
    want_psi, want_cov = _merwe_predict(est, psi, cov, qdot, theta, dt, Q, inverse)
    got = est.predict(state, qdot, theta, dt)
    np.testing.assert_allclose(got.psi, want_psi, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(got.cov, want_cov, rtol=1e-8, atol=1e-12 * np.abs(want_cov).max())
    assert got.memory.seen is False and len(got.memory.qdot_history) == 2


@pytest.mark.parametrize("name", ["ekf", "ukf"])
def test_predict_adds_the_depth_model_error_only_after_a_learning_update(name):
    """With depth_process_rel > 0 the prediction's covariance includes Q_z exactly when
    memory["seen"] says the last update learnt depth (a state fresh from reset has not)."""
    est = estimators.create(name, depth_guess=3.0, depth_process_rel=1e-2, parametrization="depth")
    psi = _psi([0.1, -0.1], [0.0, 0.05], [2.0, 2.5])
    cov = np.diag([1e-4, 1e-4, 1e-4, 1e-4, 0.5, 0.6])
    qdot, theta, dt = np.array([0.2, 0.1, -0.1]), 0.1, 0.05
    fresh = est.predict(EstimatorState(psi=psi, cov=cov), qdot, theta, dt)
    seen = est.predict(EstimatorState(psi=psi, cov=cov, memory={"seen": True}), qdot, theta, dt)
    Qz = est.depth_process_noise(psi)
    assert np.abs(Qz).max() > 1e-5
    np.testing.assert_allclose(seen.cov - fresh.cov, Qz, rtol=1e-9, atol=1e-15)
    if name == "ekf":
        F = est.state_jacobian(psi, qdot, theta, dt)
        np.testing.assert_allclose(fresh.cov, F @ cov @ F.T + est.process_noise(psi, qdot, theta, dt), rtol=1e-10, atol=1e-18)


def test_ukf_takes_the_geometry_and_its_sigma_point_defaults():
    """UKFEstimator(geometry) uses that geometry (its prediction is rigid motion for it), its repr
    names its class, and alpha, beta, kappa default to 0.1, 2, 0."""
    from estimators.ekf import EKFEstimator
    from estimators.ukf import UKFEstimator

    ukf = UKFEstimator(ODD, f=ODD_F)
    assert ukf.geometry == ODD and (ukf.alpha, ukf.beta, ukf.kappa) == (0.1, 2.0, 0.0)
    assert repr(ukf).startswith("UKFEstimator(Dx=0.2, Cx=-0.03, Cy=0.04, f=1.5, ")
    assert repr(EKFEstimator(ODD)).startswith("EKFEstimator(Dx=0.2, ")
    psi, qdot = _psi([0.1, -0.2], [0.15, -0.05], [1.5, 2.5]), np.array([0.3, -0.4, 0.6])
    state = ukf.reset(Measurement(s=psi[:4], z=psi[4:]))
    got = ukf.predict(state, qdot, 0.2, 0.1)
    # the sigma points' mean is the flow to its curvature times the prior (1 px): observed 4e-8;
    # the paper geometry instead of ODD would be off by ~1e-3
    assert rel_err(got.psi, robot.geometric_flow(psi, qdot, 0.2, 0.1, ODD, ODD_F)) <= 1e-6


def test_ekf_predicts_a_state_the_exact_flow_accepts_next_to_the_bound():
    """A state just inside the dense check's bound (it ends within L h / 2 of the camera plane):
    the exact flow accepts it, so the EKF predicts it too; its Jacobians, taken at velocities and
    periods a step away (where the same state is no longer cleared), check no depth. (The UKF
    sends its sigma points through the checked flow: it may report such a state.)"""
    case = DENSE_CASES["approaching"]
    qdot, theta, dt = np.array(case["qdot"]), case["theta"], case["dt"]
    above, _ = _tuned(1, case)
    est = estimators.create("ekf", Dx=ODD.Dx, Cx=ODD.Cx, Cy=ODD.Cy, f=ODD_F, parametrization="depth")
    with pytest.raises(DepthCrossingError):  # a step of the period away, the screen would report it
        est.propagate(above, qdot, theta, dt + 1e-7)
    out = est.predict(EstimatorState(psi=above, cov=np.eye(3) * 1e-12), qdot, theta, dt)
    assert rel_err(out.psi, robot.geometric_flow(above, qdot, theta, dt, ODD, ODD_F)) <= 1e-9
    G, gT = est.input_jacobians(above, qdot, theta, dt)
    assert np.isfinite(G).all() and np.isfinite(gT).all()


def test_sinc_array_any_shape_without_warnings():
    """sinc_array(u) = sin(u) / u with its limit 1 at u = 0, for any shape, and no 0/0 warning."""
    u = np.array([[0.0, 1e-300, -0.5], [2.0, 0.0, -1e-8]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = exact_mod.sinc_array(u)
    assert got.shape == u.shape
    want = np.array([[1.0 if x == 0.0 else math.sin(x) / x for x in row] for row in u])
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=0)
    assert exact_mod.sinc_scalar(0.0) == 1.0 and exact_mod.sinc_scalar(-0.5) == math.sin(-0.5) / -0.5


# -- what the base class does around an implementation ----------------------------------------


class _RowByRow(exact_mod.ExactEstimator):
    """``exact`` declared unbatched: the base class hands it one sample at a time."""

    name = "exact-row-by-row"
    batched = False


def test_an_unbatched_estimator_names_the_sample_of_the_batch_that_crosses():
    """Sample 2 of 3 crosses (5 cm ahead, 5 m/s for 50 ms). An unbatched estimator sees it as a batch of one,
    sample 0; the error must still name sample 2 (scipy and plugins said sample 0)."""
    P = np.array([[0.1, -0.2, 2.0], [0.1, -0.2, 2.0], [0.2, 0.25, 0.01]])
    Q = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    for est in (estimators.create("exact"), estimators.create("scipy"), _RowByRow()):
        with pytest.raises(DepthCrossingError, match=r"\(sample 2\)") as info:
            est.propagate(P, Q, 0.0, 0.05)
        assert list(info.value.samples) == [2] and list(info.value.points) == [0], type(est).__name__


class _Echo(exact_mod.ExactEstimator):
    """A careless implementation: it answers its (validated) input, or a float32 copy, or the wrong shape."""

    name = "echo"
    _fast_path = FastPath()  # the checked array path only
    answer = "input"

    def _propagate(self, psi, qdot, theta, dt):
        return {"input": psi, "float32": psi.astype(np.float32), "short": psi[:, :3]}[self.answer]


def test_the_result_of_an_implementation_is_a_float64_array_of_its_own():
    psi = np.array([0.1, -0.2, 0.3, 0.05, 2.0, 1.5])
    est = _Echo()
    for given in (psi, psi[None]):
        out = est.propagate(given, np.zeros(3), 0.0, 0.05)
        assert out.dtype == np.float64 and out.shape == given.shape and not np.shares_memory(out, given)
        out[...] = 7.0
        assert given.max() == 2.0  # the caller's array is untouched
    est.answer = "float32"
    assert est.propagate(psi, np.zeros(3), 0.0, 0.05).dtype == np.float64
    est.answer = "short"
    with pytest.raises(RuntimeError, match=r"^_Echo\._propagate returned shape \(1, 3\) for psi of shape \(1, 6\)"):
        est.propagate(psi, np.zeros(3), 0.0, 0.05)


def test_a_near_miss_is_reported_as_near_not_as_a_crossing():
    """The dense check's slope bound cannot clear a point that comes within L dt / 128 of the camera plane: it
    is reported (conservatively) but the message says how near, not that it crosses; among several points
    the one sampled nearest the camera is named."""
    psi, qdot, theta, dt = np.array([0.12, 0.78, 0.66]), np.array([-19.5, 2.9, -17.2]), 2.33, 0.214
    est = estimators.create("exact")
    truth = geometric_depths(psi, qdot, theta, np.linspace(0.0, dt, 4001), est.geometry, est.f)
    assert 0.13 < truth.min() < 0.15  # it never crosses (0.1398)
    with pytest.raises(DepthCrossingError, match=r"^depth of point 0 \(sample 0\) comes within [0-9.e-]+ m of the "
                                                 r"camera plane within the period") as info:
        est.propagate(psi, qdot, theta, dt)
    assert "crosses" not in str(info.value)

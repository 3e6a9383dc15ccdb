"""Behaviour of the encoders' delay and of the controller's filtered features that a mutation probe
found untested (issue 29, item 7, e-f).

- (e) :class:`robot.sim.encoders.Encoders`: a delay of ``(delay_steps + delay_fraction) T_s`` blends
  the sample ``delay_steps`` periods old with the one before it. On a velocity ramp that is the ramp
  read ``delay_steps + delay_fraction`` periods late: a value worked out by hand.
- (f) :class:`control.controller.SwitchingController`: the filtered features of eqs. (8) and (11)
  (the pan law reads their mean ``Y``) are moved over each period by the estimator's predicted change,
  so with noiseless measurements of a moving camera they are the measured features at every step,
  whatever ``feature_gain``: the reference is the landmark projected from the true pose.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.controller import ControlParams, SensorInput, SwitchingController
from robot.geometry import PAPER_SIM_GEOMETRY
from robot.kinematics import move
from robot.landmark import Landmark, project
from robot.sim.encoders import EncoderModel, Encoders

from tests.helpers import SEED

# --------------------------------------------------------------------------------------------
# (e) the encoders' delay applies to both samples of the blend
# --------------------------------------------------------------------------------------------


def ramp(t: float) -> np.ndarray:
    """The applied velocity at period ``t`` (a real number: the ramp between periods), linear in t."""
    return np.array([0.1 * t, -0.05 * t, 0.02 * t + 0.01])


@pytest.mark.parametrize("delay_steps, delay_fraction", [(0, 0.4), (1, 0.25), (2, 0.5), (3, 0.75)])
def test_e_a_ramp_is_read_delay_steps_plus_fraction_periods_late(delay_steps, delay_fraction):
    """Module docstring: the reading is ``(1 - a) u_{k-d} + a u_{k-d-1}``, a delay of ``(d + a) T_s``.
    On a linear ramp ``u_k = ramp(k)`` that is ``ramp(k - d - a)`` once both samples exist (k > d);
    before, the first sample stands in for the missing ones (``ramp(0)``).

    Tolerance 1e-15 absolute: one blend of O(1) values (two products and a sum, each rounded)."""
    enc = Encoders(EncoderModel(delay_steps=delay_steps, delay_fraction=delay_fraction))
    rng = np.random.default_rng(SEED)
    for k in range(12):
        q = enc.read_velocity(ramp(k), rng)
        want = ramp(k - delay_steps - delay_fraction) if k > delay_steps else ramp(0)
        np.testing.assert_allclose(q, want, rtol=0, atol=1e-15, err_msg=f"period {k}")


def test_e_a_step_shows_the_delay_line():
    """A step of the applied velocity at period 5 (0 before, 1 after), delay 2.5 periods: the reading
    is 0 up to period 6, 0.5 at period 7 (the newest sample read is the step, the one before is not),
    1 from period 8 on."""
    enc = Encoders(EncoderModel(delay_steps=2, delay_fraction=0.5))
    rng = np.random.default_rng(SEED)
    read = [float(enc.read_velocity(np.full(3, 1.0 if k >= 5 else 0.0), rng)[0]) for k in range(11)]
    assert read == [0.0] * 7 + [0.5] + [1.0] * 3


@pytest.mark.parametrize("bad", [1.0, 1.5, -0.1, math.nan])
def test_e_a_delay_fraction_is_refused_outside_zero_to_one(bad):
    """Module docstring: ``delay_fraction`` lies in [0, 1) (a whole period more is ``delay_steps``)."""
    with pytest.raises(ValueError, match="delay_fraction"):
        EncoderModel(delay_fraction=bad)


def test_e_a_delay_fraction_accepts_its_bounds():
    assert EncoderModel(delay_fraction=0.0).delay_fraction == 0.0
    assert EncoderModel(delay_fraction=math.nextafter(1.0, 0.0)).delay_fraction < 1.0


def test_e_velocity_noise_is_one_draw_per_component_added_to_the_reading():
    """White Gaussian noise of ``velocity_noise_std``: each period the reading is the applied
    velocity plus three standard normal draws of the run's generator, one per component, scaled by
    its standard deviation. A twin generator with the same seed gives the draws (not the code).

    Tolerance 1e-15 absolute: the blend with delay 0 is the applied value itself, plus one product
    and one sum of O(1) values."""
    std = np.array([0.1, 0.2, 0.3])
    enc = Encoders(EncoderModel(velocity_noise_std=tuple(std)))
    rng, twin = np.random.default_rng(SEED), np.random.default_rng(SEED)
    for k in range(6):
        q = enc.read_velocity(ramp(k), rng)
        want = ramp(k) + twin.standard_normal(3) * std
        np.testing.assert_allclose(q, want, rtol=0, atol=1e-15, err_msg=f"period {k}")


def test_e_pan_noise_is_one_draw_added_to_the_angle():
    """``pan_noise_std``: the pan reading is the angle plus one N(0, std) draw of the run's generator
    (a twin generator gives it). Tolerance 1e-15 rad: one sum of O(1) values."""
    enc = Encoders(EncoderModel(pan_noise_std=0.05))
    rng, twin = np.random.default_rng(SEED), np.random.default_rng(SEED)
    for k in range(6):
        theta = 0.1 * k - 0.2
        assert enc.read_pan(theta, rng) == pytest.approx(theta + twin.normal(0.0, 0.05), abs=1e-15)


def test_e_noiseless_encoders_draw_nothing_from_the_generator():
    """All effects are off by default: readings without noise are exact and take no random number,
    so the run's generator (shared with the other sensors) is where it was: turning the encoders'
    noise off changes nothing else in a seeded run."""
    enc = Encoders(EncoderModel(delay_steps=1, delay_fraction=0.5, drift=(0.01, 0.0, -0.02)))
    rng = np.random.default_rng(SEED)
    before = rng.bit_generator.state
    for k in range(4):
        enc.read_velocity(ramp(k), rng)
        assert enc.read_pan(0.3 * k, rng) == 0.3 * k
    assert rng.bit_generator.state == before


def test_e_float32_velocities_are_read_as_float64():
    """A driver may report the applied velocity in float32: it is converted to float64 first, so
    the reading is float64 and equal, bit for bit, to the reading of the same values given as
    float64 (a blend left in float32 would round it to 7 digits)."""
    model = EncoderModel(delay_steps=1, delay_fraction=0.3, drift=(0.01, 0.0, -0.02))
    enc32, enc64 = Encoders(model), Encoders(model)
    rng = np.random.default_rng(SEED)
    for k in range(5):
        u32 = ramp(k + 0.37).astype(np.float32)
        got, want = enc32.read_velocity(u32, rng), enc64.read_velocity(u32.astype(float), rng)
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, want, err_msg=f"period {k}")


# --------------------------------------------------------------------------------------------
# (f) the filtered features move with the estimate
# --------------------------------------------------------------------------------------------

G = PAPER_SIM_GEOMETRY
#: A 0.4 m x 0.4 m 3x3 landmark 1.5 m ahead of the camera at the goal, slightly off-centre.
LANDMARK = Landmark.grid([1.65, 0.02, 0.5], 0.4, 0.4, 3, 3, math.pi)
S_STAR, Z_STAR = project(LANDMARK.points, np.zeros(3), 0.0, G)
DT = 0.05


def _drive(feature_gain: float, d_coll: float, steps: int = 8):
    """A closed loop on perfect features: seeded velocities (not the controller's: the camera moves
    whatever the gain), the landmark projected from the true pose each period, depths known.

    Returns per step ``(s_true, s_filtered, output)``."""
    rng = np.random.default_rng(SEED)
    ctl = SwitchingController("exact", S_STAR, Z_STAR, G, 1.0, ControlParams(feature_gain=feature_gain))
    state = ctl.initial_state()
    pose, theta = np.array([-0.3, 0.08, 0.1]), -0.05
    rows = []
    for _ in range(steps):
        s, z = project(LANDMARK.points, pose, theta, G)
        seen = SensorInput(s=s, visible=np.ones(z.size, bool), depth=z, d_coll=d_coll, alpha=-math.pi / 2,
                           d_occ=math.inf, theta=theta)
        out, state = ctl.command(state, seen, DT)
        rows.append((s, state.s_filtered, out))
        qdot = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8)])
        state = ctl.predict(state, qdot, theta, DT)
        pose, theta = move(pose, theta, qdot, DT)
        theta = float(theta)
    return rows


@pytest.mark.parametrize("feature_gain", [0.25, 0.6])
def test_f_noiseless_filtered_features_do_not_lag_a_moving_camera(feature_gain):
    """``_filter_features``: the prior is last period's value moved by the estimator's prediction, so
    the camera's motion passes through without lag. With noiseless features and an exact estimator,
    the filtered features are the true projections at every step (a stale prior would lag by
    ``(1 - g)`` of each period's change, about 1e-2 here).

    Tolerance 1e-12 in image units (features are O(0.3)): the exact flow of eq. (5) against the
    projection after the exact motion, a few roundings per period (1e-15 observed in helpers)."""
    for k, (s_true, s_filtered, _) in enumerate(_drive(feature_gain, d_coll=math.inf)):
        np.testing.assert_allclose(s_filtered, s_true, rtol=0, atol=1e-12, err_msg=f"step {k}")


def test_f_noiseless_the_pan_law_does_not_depend_on_the_feature_gain():
    """Avoiding an obstacle (d_coll 0.4 m < d+ = 0.6 m): the pan rate of eq. (11) reads the mean ``Y``
    of the filtered features. Without noise the gain has nothing to average, so the commands with
    gain 0.25 are those with gain 1 (the measurement alone, the paper's law).

    Tolerance 1e-10 rad/s: the two runs differ only by the round-off of the filter's sums (1e-12 in
    the features) through the laws' gains (O(10)); a lag of the filter changes the pan rate by
    about 1e-2 rad/s."""
    reference = _drive(1.0, d_coll=0.4)
    filtered = _drive(0.25, d_coll=0.4)
    assert all(out.mu_coll > 0 for _, _, out in reference)  # the avoidance, its pan law, engaged
    for k, ((_, _, want), (_, _, got)) in enumerate(zip(reference, filtered)):
        np.testing.assert_allclose(got.q_coll, want.q_coll, rtol=0, atol=1e-10, err_msg=f"step {k}")
        np.testing.assert_allclose(got.command, want.command, rtol=0, atol=1e-10, err_msg=f"step {k}")

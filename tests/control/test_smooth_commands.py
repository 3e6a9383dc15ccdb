"""Issue #14: the applied commands switch smoothly (Sec. III-E, "smoothly switches").

paper-sim, exp-like and every layout of ``tests/layouts/`` (obstacles on either side, other starts,
landmarks, envelopes and failure windows) are run once each with ``exact``; each must succeed
without collision with at most :data:`MAX_FLIPS` flips of the applied ``omega`` and ``varpi``
(consecutive increments of opposite sign, both over 0.05 rad/s: :func:`experiments.sim.metrics.flips`).
Before the obstacle tracking (:mod:`robot.obstacle_tracking`) and the feature filter of the
controller, paper-sim had 31 and 28 flips, exp-like 24 and 30.
"""

from __future__ import annotations


import numpy as np
import pytest

from experiments.sim import closed_loop, metrics
from experiments.sim import scenario as scenarios
from tests.helpers import LAYOUTS as LAYOUT_DIR

LAYOUTS = sorted(LAYOUT_DIR.glob("*.toml"))
CASES = ["paper-sim", "exp-like", *LAYOUTS]
MAX_FLIPS = 3


@pytest.fixture(scope="module", params=CASES, ids=lambda c: c if isinstance(c, str) else c.stem)
def run(request):
    sc = scenarios.load(request.param)
    log = closed_loop.run(sc, "exact")
    return sc, log, metrics.run_metrics(log, sc)


def test_there_are_layouts_of_our_own():
    assert len(LAYOUTS) >= 3


def test_few_flips_success_no_collision(run):
    sc, log, m = run
    assert m["success"] is True and m["collided"] is False and m["aborted"] is None
    assert m["omega_flips"] <= MAX_FLIPS and m["varpi_flips"] <= MAX_FLIPS, (m["omega_flips"], m["varpi_flips"])
    # the avoidance engaged (every case has an obstacle in the way) and kept the robot off the obstacle
    assert log["mu_coll"].max() > 0.5
    assert m["min_clearance_m"] > 0.75 * sc.control.collision.minus


def test_flip_metrics_match_the_log(run):
    _, log, m = run
    q = log["q_applied"]
    assert m["omega_flips"] == metrics.flips(q[:, 1]) and m["varpi_flips"] == metrics.flips(q[:, 2])
    assert m["omega_total_variation"] == pytest.approx(float(np.abs(np.diff(q[:, 1])).sum()), rel=1e-12)


def test_tracked_distance_never_jumps_up(run):
    # d_coll is bounded by d + |v| dt from one period to the next (robot.obstacle_tracking, item 4)
    sc, log, _ = run
    d, v = log["d_coll"], np.abs(log["q_measured"][:, 0])
    both = np.isfinite(d[1:]) & np.isfinite(d[:-1])
    rise = d[1:] - d[:-1] - v[:-1] * sc.sample_period
    assert np.all(rise[both] <= 1e-9)


def test_flips_by_hand():
    assert metrics.flips([0.0, 0.1, 0.0, 0.1]) == 2
    assert metrics.flips([0.0, 0.04, 0.0]) == 0  # under the threshold
    assert metrics.flips([0.0, 0.1, 0.2, 0.3]) == 0
    with pytest.raises(ValueError, match="threshold"):
        metrics.flips([0.0, 1.0], threshold=-1.0)

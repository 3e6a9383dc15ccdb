"""One colour per estimator (experiments.plots.style): no two registered estimators share one, and a plugin
never takes a built-in's."""

from __future__ import annotations

import estimators
from experiments.plots.style import ESTIMATOR_COLORS, estimator_color


def test_every_registered_estimator_has_its_own_colour():
    names = estimators.names()
    colours = [estimator_color(n) for n in names]
    assert len(set(colours)) == len(names), dict(zip(names, colours))


def test_a_plugin_never_takes_a_built_in_colour():
    for name in ("midpoint", "mine", "test-filter-factory", "rk45", "my-ekf", "x"):
        assert estimator_color(name) not in ESTIMATOR_COLORS.values()
        assert estimator_color(name) == estimator_color(name)

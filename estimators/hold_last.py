"""``hold-last``: keep the last measured features, as a system without reconstruction does.

It is the baseline that shows what reconstruction buys: its ``propagate`` is
the identity (a zero-order hold). It declares ``baseline = True``: the shared
suite checks its interface, not its accuracy against eq. (5).
"""

from __future__ import annotations

from estimators.base import Estimator


class HoldLastEstimator(Estimator):
    """The last measurement, unchanged."""

    name = "hold-last"
    order = None
    exact = False
    batched = True
    baseline = True

    def _propagate(self, psi, qdot, theta, dt):
        return psi.copy()

"""The control loop's clock: the actual period of each step around the nominal one.

The robot's software runs on a clock that is not real-time (the paper's experiment, Sec. IV):
each period lasts the nominal ``T_s`` plus a normal draw of standard deviation ``jitter``, which
only the simulated platform knows; the estimators and the controller see the nominal period.
"""

from __future__ import annotations

import numpy as np

#: the actual period stays within [LOW, HIGH] x the nominal one (LOW > 0: time never runs backwards)
LOW, HIGH = 0.1, 1.9


def actual_period(nominal: float, jitter: float, rng: np.random.Generator, size: int | None = None):
    """``nominal`` plus a normal draw of standard deviation ``jitter``, clipped to ``[LOW, HIGH] x nominal``.

    One draw (a float) or ``size`` of them (an array); ``jitter = 0`` draws nothing and returns
    ``nominal``. The clip is symmetric about the nominal period and, for any jitter a scenario accepts
    (``< nominal / 3``), at least 2.7 standard deviations away: it only keeps a rare long tail from
    making a period zero or negative (with ``jitter = nominal / 3``, 0.3 % of draws would be).
    """
    if not jitter:
        return nominal
    lo, hi = LOW * nominal, HIGH * nominal
    if size is None:
        return min(max(nominal + float(rng.normal(0.0, jitter)), lo), hi)
    return np.clip(nominal + rng.normal(0.0, jitter, size), lo, hi)

"""Encoders: the velocities and pan angle the robot reports, with optional noise, delay and drift.

All effects are off by default (the paper's simulation). In the experiment
(Sec. IV) the encoder velocities arrive "with a small delay and drift":
``delay_steps`` returns the velocity applied that many periods ago, and
``delay_fraction`` (in [0, 1)) adds a fraction of a period by blending in the
one before (a delay of ``(delay_steps + delay_fraction) T_s``); ``drift``
adds a constant bias to each velocity (m/s, rad/s, rad/s: the odometry then
drifts linearly in time), and ``velocity_noise_std`` / ``pan_noise_std`` add
white Gaussian noise.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from robot.checks import reject_boolean_fields


@dataclass(frozen=True)
class EncoderModel:
    velocity_noise_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pan_noise_std: float = 0.0
    delay_steps: int = 0
    delay_fraction: float = 0.0
    drift: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        if int(self.delay_steps) != self.delay_steps or self.delay_steps < 0:
            raise ValueError(f"delay_steps must be an integer >= 0, got delay_steps = {self.delay_steps!r}")
        if not 0.0 <= self.delay_fraction < 1.0:
            raise ValueError(f"delay_fraction must be in [0, 1), got delay_fraction = {self.delay_fraction!r}")
        # `not x >= 0` and isfinite: a NaN noise would otherwise pass and draw NaN readings, or none
        if len(self.velocity_noise_std) != 3 or not all(math.isfinite(x) and x >= 0 for x in self.velocity_noise_std):
            raise ValueError(f"velocity_noise_std must be 3 finite values >= 0, got {self.velocity_noise_std!r}")
        if not (math.isfinite(self.pan_noise_std) and self.pan_noise_std >= 0):
            raise ValueError(f"pan_noise_std must be a finite number >= 0, got pan_noise_std = {self.pan_noise_std!r}")
        if len(self.drift) != 3 or not all(math.isfinite(x) for x in self.drift):
            raise ValueError(f"drift must be 3 finite velocity biases (v, omega, varpi), got drift = {self.drift!r}")


@dataclass
class Encoders:
    """Stateful reader (it holds the delay line); one per run."""

    model: EncoderModel = field(default_factory=EncoderModel)
    _history: deque = field(default_factory=deque, init=False, repr=False)

    def read_velocity(self, applied, rng: np.random.Generator) -> np.ndarray:
        """Measured ``qdot`` for the velocity ``applied`` over the last period."""
        m = self.model
        self._history.append(np.array(applied, dtype=float))
        while len(self._history) > m.delay_steps + 2:
            self._history.popleft()
        h = list(self._history)
        newest = h[-1 - min(m.delay_steps, len(h) - 1)]
        older = h[-2 - min(m.delay_steps, len(h) - 2)] if len(h) >= 2 else newest
        q = (1.0 - m.delay_fraction) * newest + m.delay_fraction * older
        q += np.asarray(m.drift)
        if any(m.velocity_noise_std):
            q += rng.normal(0.0, 1.0, 3) * np.asarray(m.velocity_noise_std)
        return q

    def read_pan(self, theta: float, rng: np.random.Generator) -> float:
        """Measured pan angle."""
        return theta + (float(rng.normal(0.0, self.model.pan_noise_std)) if self.model.pan_noise_std > 0 else 0.0)

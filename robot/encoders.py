"""Encoders: the velocities and pan angle the robot reports, with optional noise, delay and drift.

All effects are off by default (the paper's simulation). In the experiment
(Sec. IV) the encoder velocities arrive "with a small delay and drift":
``delay_steps`` returns the velocity applied that many periods ago, ``drift``
adds a bias growing linearly in time (per component, units per second), and
``velocity_noise_std`` / ``pan_noise_std`` add white Gaussian noise.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class EncoderModel:
    velocity_noise_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pan_noise_std: float = 0.0
    delay_steps: int = 0
    drift: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if int(self.delay_steps) != self.delay_steps or self.delay_steps < 0:
            raise ValueError(f"delay_steps must be an integer >= 0, got delay_steps = {self.delay_steps!r}")
        if len(self.velocity_noise_std) != 3 or min(self.velocity_noise_std) < 0:
            raise ValueError(f"velocity_noise_std must be 3 values >= 0, got {self.velocity_noise_std!r}")
        if self.pan_noise_std < 0:
            raise ValueError(f"pan_noise_std must be >= 0, got pan_noise_std = {self.pan_noise_std!r}")
        if len(self.drift) != 3:
            raise ValueError(f"drift must be 3 values (v, omega, varpi per second), got drift = {self.drift!r}")


@dataclass
class Encoders:
    """Stateful reader (it holds the delay line); one per run."""

    model: EncoderModel = field(default_factory=EncoderModel)
    _history: deque = field(default_factory=deque, init=False, repr=False)

    def read_velocity(self, applied, t: float, rng: np.random.Generator) -> np.ndarray:
        """Measured ``qdot`` for the velocity ``applied`` over the period starting at ``t``."""
        m = self.model
        self._history.append(np.array(applied, dtype=float))
        while len(self._history) > m.delay_steps + 1:
            self._history.popleft()
        q = self._history[0].copy()
        q += np.asarray(m.drift) * t
        if any(m.velocity_noise_std):
            q += rng.normal(0.0, 1.0, 3) * np.asarray(m.velocity_noise_std)
        return q

    def read_pan(self, theta: float, rng: np.random.Generator) -> float:
        """Measured pan angle."""
        return theta + (float(rng.normal(0.0, self.model.pan_noise_std)) if self.model.pan_noise_std > 0 else 0.0)

"""Risk parameters ``mu_coll`` and ``mu_occ`` (Sec. III-A) with the hold of Remark 2.

Smooth rise: ``mu(d) = S((d_0 - d) / (d_0 - d_-))`` with the C2 "smootherstep"
``S(x) = 6x^5 - 15x^4 + 10x^3`` clipped to [0, 1]: 0 for ``d >= d_0``, 1 for
``d <= d_-``, monotone and twice differentiable in between. The same with
``D_0``, ``D_-`` for ``mu_occ(d_occ)``.

Hold and release (our choice; the paper defers to its refs 6, 7 and 22):

- *hold*: while a risk is engaged, ``mu`` never decreases (it is the running
  maximum of the raw value), so once it reaches 1 it stays 1 (Remark 2).
  Holding any level reached, not only 1, keeps the blend from chattering when
  the robot hovers between envelopes.
- *release*: for ``mu_coll``, when the robot is outside ``xi_0``
  (``d_coll >= d_0``) and the landmark, where the camera looks (pan angle
  ``theta`` in ``F_M``), lies on the free side of the obstacle: the cosine of
  the angle between ``theta`` and the obstacle's outward normal
  (``alpha + pi/2``) is at least ``release_cos`` (0.3 by default, a margin
  against chattering while the robot slides along ``xi_0``); or when
  ``d_coll > d_+``. The obstacle then no longer stands between the robot and
  its goal. Releasing on the velocity of the visual servoing instead chatters:
  along ``xi_0`` that velocity is tangent to the obstacle. For ``mu_occ``, when every feature
  is seen again and no occluder is within ``D_+`` of them. Once released,
  ``mu`` decays as ``exp(-t / tau_release)`` (never below its raw value), so
  that the switch back is smooth; a new rise re-engages the hold.
- total image loss forces ``mu_occ = 1`` (Sec. III-B).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from robot.checks import reject_boolean_fields


@dataclass(frozen=True)
class Envelopes:
    """Three distances ``minus < zero < plus`` (``d-, d0, d+`` in metres or ``D-, D0, D+`` in pixels)."""

    minus: float
    zero: float
    plus: float
    name: str = "d"

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        if not (0 <= self.minus < self.zero < self.plus) or not all(map(math.isfinite, (self.minus, self.zero, self.plus))):
            raise ValueError(
                f"envelopes must satisfy 0 <= {self.name}- < {self.name}0 < {self.name}+, got "
                f"{self.name}- = {self.minus!r}, {self.name}0 = {self.zero!r}, {self.name}+ = {self.plus!r}"
            )


def smootherstep(x: float) -> float:
    """``6x^5 - 15x^4 + 10x^3`` on [0, 1], clipped outside: C2, monotone, from 0 to 1."""
    x = min(max(x, 0.0), 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def mu_raw(d: float, env: Envelopes) -> float:
    """Risk from a distance: 0 beyond the zero envelope, 1 inside the minus envelope (Sec. III-A)."""
    if math.isnan(d):
        raise ValueError(f"{env.name} must be a number, got {env.name} = nan")
    return smootherstep((env.zero - d) / (env.zero - env.minus))


def mu_coll(d_coll: float, env: Envelopes) -> float:
    """``mu_coll(d_coll)``, Sec. III-A, without hold."""
    return mu_raw(d_coll, env)


def mu_occ(d_occ: float, env: Envelopes) -> float:
    """``mu_occ(d_occ)``, Sec. III-A, without hold."""
    return mu_raw(d_occ, env)


@dataclass(frozen=True)
class HeldRisk:
    """A risk parameter with its hold: the current value and whether it is engaged."""

    value: float = 0.0
    engaged: bool = False


def hold_and_release(prev: HeldRisk, raw: float, release: bool, dt: float, tau_release: float) -> HeldRisk:
    """One period of the hold/release rule of the module docstring."""
    if not release and (prev.engaged or raw > 0.0):
        return HeldRisk(max(raw, prev.value), True)
    decayed = prev.value * math.exp(-dt / tau_release)
    return HeldRisk(max(raw, decayed if decayed > 1e-9 else 0.0), False)

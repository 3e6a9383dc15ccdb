"""What a platform is: the camera's twist as a function of the platform's inputs and configuration.

A platform carries the camera. Its inputs ``u`` (held over a control period) and its configuration
``q`` give the camera's velocity written in the camera's own frame, the 6-dof twist

    nu = (v_x, v_y, v_z, omega_x, omega_y, omega_z) = J(q) u,

which is the role of ``J_r(theta)`` in eq. (1) of the paper (there reduced to the three entries a
cart with a pan platform can produce). The camera frame is the one of the visual-servoing
literature: ``z`` along the optical axis, and a point's image moves by ``L(s, depth) nu``.

Every method is pure and batched: ``u`` is ``(..., n_inputs)``, ``q`` ``(..., n_configuration)``
(``(..., 0)`` for a platform whose twist needs no configuration), and leading axes broadcast.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from robot.checks import require_finite


@dataclass(frozen=True)
class InputLimits:
    """Bounds on each input: ``low[i] <= u[i] <= high[i]``, in the units of :attr:`Platform.inputs`."""

    low: tuple[float, ...]
    high: tuple[float, ...]

    def __post_init__(self) -> None:
        low, high = require_finite("low", self.low), require_finite("high", self.high)
        if low.shape != high.shape or low.ndim != 1:
            raise ValueError(f"low and high must be two 1-D sequences of one length, got shapes {low.shape} and {high.shape}")
        bad = np.flatnonzero(~(low <= high))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"low must be <= high, got low[{i}] = {low[i]} > high[{i}] = {high[i]}")
        object.__setattr__(self, "low", tuple(low.tolist()))
        object.__setattr__(self, "high", tuple(high.tolist()))

    @classmethod
    def symmetric(cls, bounds) -> "InputLimits":
        """``-bounds <= u <= bounds``."""
        b = require_finite("bounds", bounds)
        return cls(tuple((-b).tolist()), tuple(b.tolist()))

    def clip(self, u) -> np.ndarray:
        """``u`` brought into the bounds, entry by entry."""
        return np.clip(np.asarray(u, dtype=float), self.low, self.high)


class Platform(ABC):
    """A robot that carries the camera; subclasses are small frozen dataclasses.

    To implement a platform
    -----------------------
    1. Set the class data ``name``, ``inputs`` (one ``"name [unit]"`` per entry of ``u``) and
       ``configuration`` (one per entry of ``q``; empty if the twist does not depend on it).
    2. Implement :meth:`_camera_twist` (checked, broadcast arrays in; ``(..., 6)`` out) and
       :meth:`_advance` (``q`` after ``dt`` with ``u`` held, exact where the motion allows).
    3. Give :attr:`limits`, the input bounds.
    4. Optionally implement :meth:`_camera_motion`: the camera's exact displacement over a period, which
       gives every feature of a static scene a closed-form flow (features depend on the relative pose
       only, not on the path; a mobile base's pose and a joint angle under constant rates are exact).
    5. Register it: ``robot.platforms.register("my-robot", MyPlatform)``, or from your package's
       ``pyproject.toml`` under ``[project.entry-points."visloss.platforms"]``.
    """

    name: ClassVar[str] = ""
    inputs: ClassVar[tuple[str, ...]] = ()
    configuration: ClassVar[tuple[str, ...]] = ()

    @property
    @abstractmethod
    def limits(self) -> InputLimits:
        """Bounds on the inputs."""

    def camera_twist(self, u, q) -> np.ndarray:
        """The camera's twist ``(v, omega)`` in its own frame, ``(..., 6)``: the role of ``J_r`` in eq. (1)."""
        u, q = self.check(u, q)
        return self._camera_twist(u, q)

    def advance(self, q, u, dt) -> np.ndarray:
        """The configuration after ``dt`` seconds with ``u`` held, ``(..., n_configuration)``."""
        u, q = self.check(u, q)
        dt = require_finite("dt", dt)
        if not (dt >= 0).all():
            raise ValueError(f"dt must be >= 0, got dt = {dt.min()}")
        return self._advance(q, u, dt)

    def camera_motion(self, u, q, dt) -> tuple[np.ndarray, np.ndarray]:
        """The camera's displacement over ``dt`` with ``u`` held from ``q``, as the map of a fixed point's camera
        coordinates ``P -> R P + p``: ``(R (..., 3, 3), p (..., 3))``; only for platforms that give one
        (:attr:`has_camera_motion`)."""
        if not self.has_camera_motion:
            raise NotImplementedError(f"platform {self.name!r} gives no exact camera motion over a period")
        u, q = self.check(u, q)
        dt = require_finite("dt", dt)
        if not (dt >= 0).all():
            raise ValueError(f"dt must be >= 0, got dt = {dt.min()}")
        return self._camera_motion(u, q, dt)

    @classmethod
    def has_camera_motion_defined(cls) -> bool:
        """Whether the class implements :meth:`_camera_motion` (read without building an instance)."""
        return cls._camera_motion is not Platform._camera_motion

    @property
    def has_camera_motion(self) -> bool:
        """Whether :meth:`camera_motion` is available: the pair with points or lines then has a closed form."""
        return self.has_camera_motion_defined()

    def _camera_motion(self, u: np.ndarray, q: np.ndarray, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def check(self, u, q) -> tuple[np.ndarray, np.ndarray]:
        """``u`` and ``q`` as finite float arrays of this platform's sizes, or a ``ValueError`` naming the bad one
        (``q = None`` stands for the empty configuration of a platform that has none)."""
        if q is None:
            if self.configuration:
                raise ValueError(f"q is required for platform {self.name!r}: q = ({', '.join(self.configuration)})")
            q = ()
        u, q = require_finite("u", u), require_finite("q", q)
        for label, arr, names in (("u", u, self.inputs), ("q", q, self.configuration)):
            if arr.ndim == 0 or arr.shape[-1] != len(names):
                raise ValueError(f"{label} must have shape (..., {len(names)}) = ({', '.join(names)}) for platform "
                                 f"{self.name!r}, got shape {arr.shape}")
        return u, q

    @abstractmethod
    def _camera_twist(self, u: np.ndarray, q: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _advance(self, q: np.ndarray, u: np.ndarray, dt: np.ndarray) -> np.ndarray: ...

    def describe(self) -> dict[str, object]:
        """Name, inputs, configuration and limits, for ``visloss platforms`` and the docs."""
        return {"name": self.name, "inputs": list(self.inputs), "configuration": list(self.configuration),
                "limits": {"low": list(self.limits.low), "high": list(self.limits.high)}}


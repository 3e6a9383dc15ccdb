"""What a visual feature is: image measurements ``s``, a depth-like state, and how both move with the camera.

The state of ``n`` features of one kind is ``psi = (s, depth)``: the ``n * size`` image entries
first (feature after feature), then the ``n * depth_size`` depth-like entries, the layout of the
paper's ``psi = (X_1, Y_1, ..., X_n, Y_n, z_1, ..., z_n)``. Under the camera twist ``nu`` the image
part moves by the interaction matrix, ``ds/dt = L(s, depth) nu`` (Chaumette & Hutchinson, *Visual
servo control I*, IEEE RAM 2006, eq. (3)), and the depth-like part by a rule of the feature's own.
Image entries are in units of the focal length ``f``, as in the paper. Every function takes a
leading batch axis.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from robot.checks import require_finite, require_positive


class Feature(ABC):
    """A kind of visual feature; its instances are stateless (the parameters live in ``psi`` and ``f``).

    Subclasses set ``name``, ``size`` (entries of ``s`` per feature), ``depth_names`` (one per
    depth-like entry) and implement :meth:`interaction`, :meth:`rates` and :meth:`check_depth`.
    """

    name: ClassVar[str] = ""
    size: ClassVar[int] = 2
    depth_names: ClassVar[tuple[str, ...]] = ()

    @property
    def depth_size(self) -> int:
        return len(self.depth_names)

    def count(self, psi) -> int:
        """How many features a state ``(..., m)`` holds, or a ``ValueError`` if ``m`` does not fit."""
        m = np.shape(psi)[-1] if np.ndim(psi) else 0
        per = self.size + self.depth_size
        if m == 0 or m % per:
            raise ValueError(f"psi must have shape (..., {per} n) for {self.name} (s then {', '.join(self.depth_names)}), "
                             f"got shape {np.shape(psi)}")
        return m // per

    def split(self, psi) -> tuple[np.ndarray, np.ndarray]:
        """``(s, depth)`` of ``psi``: ``(..., n, size)`` and ``(..., n, depth_size)``."""
        psi = require_finite("psi", psi)
        n = self.count(psi)
        lead = psi.shape[:-1]
        s = psi[..., : n * self.size].reshape(lead + (n, self.size))
        return s, psi[..., n * self.size :].reshape(lead + (n, self.depth_size))

    def join(self, s, depth) -> np.ndarray:
        """``psi`` from ``s`` ``(..., n, size)`` and ``depth`` ``(..., n, depth_size)``."""
        s, depth = np.asarray(s, dtype=float), np.asarray(depth, dtype=float)
        lead = np.broadcast_shapes(s.shape[:-2], depth.shape[:-2])
        s = np.broadcast_to(s, lead + s.shape[-2:]).reshape(lead + (-1,))
        depth = np.broadcast_to(depth, lead + depth.shape[-2:]).reshape(lead + (-1,))
        return np.concatenate([s, depth], axis=-1)

    def psi_dot(self, psi, twist, f: float = 1.0) -> np.ndarray:
        """``d psi / dt`` under the camera twist ``(..., 6)``: the image part ``L nu`` and the depth-like rule."""
        f = float(require_positive("f", f))
        s, depth = self.split(psi)
        twist = require_finite("twist", twist)
        if twist.shape[-1:] != (6,):
            raise ValueError(f"twist must have shape (..., 6) = (v_x, v_y, v_z, omega_x, omega_y, omega_z), got "
                             f"shape {twist.shape}")
        s_dot, depth_dot = self.rates(s, depth, twist[..., None, :], f)
        return self.join(s_dot, depth_dot)

    @abstractmethod
    def interaction(self, s, depth, f: float = 1.0) -> np.ndarray:
        """The interaction matrix of ``n`` features, ``(..., n * size, 6)`` (rows feature after feature)."""

    @abstractmethod
    def rates(self, s, depth, twist, f: float) -> tuple[np.ndarray, np.ndarray]:
        """``(ds/dt, d depth/dt)`` for ``s`` ``(..., n, size)``, ``depth`` ``(..., n, depth_size)`` and the twist
        ``(..., 1, 6)``, without forming the matrix."""

    @abstractmethod
    def check_depth(self, depth) -> None:
        """Raise ``ValueError`` naming the entry if a depth-like state is outside its domain."""

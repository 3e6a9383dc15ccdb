"""The model's elementary formulas, each written once, with the math functions passed in.

Python floats (``math``), numpy arrays, JAX and numba each need their own sine, cosine and
element-wise choice; the formula does not change. So each rule here takes them as arguments
(the pattern of :func:`estimators.exact.flow_coefficients`), with ``math``'s as defaults, and
every caller, float path or array path, evaluates this one text. numba compiles these functions
directly (``numba.njit(sinc)``), given compiled ``sin`` and ``where``.
"""

from __future__ import annotations

import math


def choose(condition, if_true, if_false):
    """``if_true`` if ``condition`` else ``if_false``: ``np.where`` for one Python float."""
    return if_true if condition else if_false


def sinc(u, sin=math.sin, where=choose):
    """``sin(u) / u`` with its limit 1 at ``u = 0``: the chord of the unicycle arc and the flow of eq. (6).

    Unnormalized, unlike ``np.sinc``; for arrays pass ``np.sin, np.where``. ``sin(u) / u`` is
    correctly rounded to about 1 ulp for every ``u != 0``, subnormals included.
    """
    zero = u == 0.0
    return where(zero, 1.0, sin(u) / where(zero, 1.0, u))


def wrap_angle(a):
    """Angle ``a`` (rad, float or array) brought into ``[-pi, pi)``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def arc(x, y, phi, v, omega, tau, sin=math.sin, cos=math.cos, sinc=sinc):
    """Unicycle pose ``(x, y, phi)`` after ``tau`` at constant ``(v, omega)``: the exact circular arc.

    The chord ``v tau sinc(omega tau / 2)`` points along ``phi + omega tau / 2`` (module
    :mod:`robot.kinematics`), which stays exact and finite at and near ``omega = 0``.
    """
    half = 0.5 * omega * tau
    chord = v * tau * sinc(half)
    mid = phi + half
    return x + chord * cos(mid), y + chord * sin(mid), phi + omega * tau

"""Typed values of a scenario's TOML (numbers, lists, tables), each refusal naming the field it read.

TOML has booleans, ``nan`` and ``inf``; a scenario's numbers are none of these. The readers refuse
them with the field's dotted name (``start.pose[1]``, ``landmark.width``) before anything is built.
"""

from __future__ import annotations

import math
import typing
from typing import Any

import numpy as np

from robot.checks import number

#: No number of a scenario comes near this in its unit (m, s, px, rad, gains): 1e6 m is a world of 1000 km,
#: 1e6 s a period of 11 days. A value beyond it is a typo or a probe, and let in it surfaces far from its
#: field (a grid 1e300 m wide put a point "behind the camera at depth -4991...", 300 digits on).
MAX_MAGNITUDE = 1e6


class ScenarioError(ValueError):
    """A scenario field is missing, unknown, of the wrong type or out of range."""


def coerce(where: str, value: Any, kind) -> Any:
    """``value`` as ``kind`` (``float``, ``int``, ``bool``, ``str`` or a tuple of them), else an error naming ``where``."""
    origin = typing.get_origin(kind)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{where} must be a number, got {value!r}")
        return sensible(where, value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where} must be an integer, got {number(value)}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{where} must be true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where} must be a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(kind)
        if not isinstance(value, list) or len(value) != len(args):
            raise ScenarioError(f"{where} must be a list of {len(args)} numbers, got {value!r}")
        return tuple(coerce(f"{where}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args)))
    return value


def table(where: str, data) -> dict:
    """A copy of the TOML table ``data``, or an error naming ``[where]`` if it is not a table."""
    if not isinstance(data, dict):
        raise ScenarioError(f"[{where}] must be a table, got {data!r}")
    return dict(data)


def vector(where: str, value, size: int) -> np.ndarray:
    """A list of ``size`` finite numbers as a float array, else an error naming ``where`` (or its entry)."""
    if not isinstance(value, list) or len(value) != size or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ScenarioError(f"{where} must be a list of {size} numbers, got {value!r}")
    return np.array([finite(f"{where}[{i}]", sensible(f"{where}[{i}]", v)) for i, v in enumerate(value)])


def plain_name(where: str, name: str, error: type[ValueError] = ScenarioError) -> str:
    """``name`` if it can name a results folder (not empty, printable, no path separator, not ``.`` or ``..``)."""
    if not name or name in (".", "..") or any(c in name for c in "/\\") or not name.isprintable():
        raise error(f"{where} must be a plain name (it names results' folders: no '/', '\\', '.' or '..'), got {name!r}")
    return name


def finite(where: str, value):
    """``value`` if it is finite (TOML has nan and inf; no field of a scenario means either), else an error naming it."""
    if not math.isfinite(value):
        raise ScenarioError(f"{where} must be a finite number, got {number(value)}")
    return value


def sensible(where: str, value: int | float) -> float:
    """``value`` as a float if its magnitude is at most :data:`MAX_MAGNITUDE`, else an error naming ``where``
    (an int of 400 digits too, which ``float`` would refuse with an OverflowError). nan and inf pass:
    :func:`finite` names them as not finite."""
    if abs(value) > MAX_MAGNITUDE and not (isinstance(value, float) and math.isinf(value)):
        raise ScenarioError(f"{where} = {number(value)} is an absurd magnitude: no number of a scenario exceeds "
                            f"{MAX_MAGNITUDE:g} in its unit (m, s, px, rad)")
    return float(value)

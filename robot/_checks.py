"""Input checks shared by the robot model: errors name the parameter and the bad value."""

from __future__ import annotations

import math

import numpy as np


def reject_boolean(name: str, value) -> None:
    """Raise if ``value`` is a boolean (or holds one): numpy would silently read ``True`` as 1.

    Arrays are judged by their dtype (free on the hot path); lists and tuples entry by entry.
    """
    if isinstance(value, (bool, np.bool_)) or getattr(value, "dtype", None) == np.bool_:
        raise ValueError(f"{name} must be a number, not a boolean, got {name} = {value!r}")
    if isinstance(value, (list, tuple)) and any(isinstance(v, (bool, np.bool_)) for v in np.ravel(np.array(value, dtype=object))):
        raise ValueError(f"{name} must hold numbers, not booleans, got {name} = {value!r}")


def reject_boolean_fields(obj) -> None:
    """For a parameters dataclass: no field that is not declared ``bool`` holds a boolean."""
    import dataclasses

    for f in dataclasses.fields(obj):
        if "bool" not in str(f.type):
            reject_boolean(f.name, getattr(obj, f.name))


def require_finite(name: str, value) -> np.ndarray:
    """Return ``value`` as a float array, or raise naming the first non-finite entry (or a boolean)."""
    reject_boolean(name, value)
    arr = np.asarray(value, dtype=float)
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        where = f"{name}[{', '.join(map(str, bad))}]" if arr.ndim else name
        raise ValueError(f"{name} must be finite, got {where} = {float(arr[tuple(bad)])!r}")
    return arr


def require_positive(name: str, value) -> np.ndarray:
    """Return ``value`` as a finite float array with every entry > 0, or raise naming the entry."""
    arr = require_finite(name, value)
    if not (arr > 0).all():
        bad = np.argwhere(~(arr > 0))[0]
        where = f"{name}[{', '.join(map(str, bad))}]" if arr.ndim else name
        raise ValueError(f"{name} must be > 0, got {where} = {float(arr[tuple(bad)])!r}")
    return arr


def require_positive_fields(obj, names) -> None:
    """For a parameters dataclass: every field in ``names`` must be a finite number > 0, named in the error."""
    for name in names:
        value = getattr(obj, name)
        reject_boolean(name, value)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {name} = {value!r}")

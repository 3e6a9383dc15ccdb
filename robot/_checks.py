"""Input checks shared by the robot model: errors name the parameter and the bad value."""

from __future__ import annotations

import math

import numpy as np


def require_finite(name: str, value) -> np.ndarray:
    """Return ``value`` as a float array, or raise naming the first non-finite entry."""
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
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {name} = {value!r}")

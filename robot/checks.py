"""Input checks shared by the packages (the robot model, the estimators, the controller, the scenario readers): errors name the parameter and the bad value."""

from __future__ import annotations

import math
import numbers

import numpy as np

#: beyond this magnitude a number in a message is written as ``:.3g`` (``-4.99e+299``), never in full
SHORT_ABOVE = 1e6


def number(value, decimals: int | None = None) -> str:
    """``value`` as an error message writes it: short whatever its magnitude (the one formatting of the package).

    ``decimals=None``: the shortest form that reads back (a value the user gave: ``0.30000000000000004`` stays
    itself); an integer: that many decimals (a computed value, a depth in mm). Either way ``nan``, ``inf`` and
    ``-inf`` are written so, and a magnitude beyond :data:`SHORT_ABOVE` (or a nonzero one that fixed decimals
    would show as 0) as ``:.3g``: ``f"{-4.99e299:.3f}"`` is 300 digits. An int is written whole up to 15 digits,
    beyond as its sign, first digits and exponent (it may be too large for a float); anything that is not a
    real number is its ``repr``.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return repr(value)
    if isinstance(value, numbers.Integral) and abs(int(value)) >= 10**15:  # a count or a seed: exact up to 15 digits
        m = abs(int(value))
        exp = int(math.log10(m))  # not len(str(m)): str refuses an int of more than 4300 digits
        exp -= m < 10**exp  # log10's rounding just below a power of 10
        lead = str(m // 10 ** (exp - 2))
        return f"{'-' if value < 0 else ''}{lead[0]}.{lead[1:3]}e+{exp:02d}"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    x = float(value)
    if not math.isfinite(x):
        return repr(x)  # 'nan', 'inf', '-inf'
    if abs(x) > SHORT_ABOVE or (decimals is not None and x != 0 and abs(x) < 0.5 * 10.0 ** -decimals):
        return f"{x:.3g}"
    return repr(x) if decimals is None else f"{x:.{decimals}f}"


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
        raise ValueError(f"{name} must be finite, got {where} = {number(arr[tuple(bad)])}")
    return arr


def require_positive(name: str, value) -> np.ndarray:
    """Return ``value`` as a finite float array with every entry > 0, or raise naming the entry."""
    arr = require_finite(name, value)
    if not (arr > 0).all():
        bad = np.argwhere(~(arr > 0))[0]
        where = f"{name}[{', '.join(map(str, bad))}]" if arr.ndim else name
        raise ValueError(f"{name} must be > 0, got {where} = {number(arr[tuple(bad)])}")
    return arr


def require_positive_fields(obj, names) -> None:
    """For a parameters dataclass: every field in ``names`` must be a finite number > 0, named in the error."""
    for name in names:
        value = getattr(obj, name)
        reject_boolean(name, value)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {name} = {number(value)}")

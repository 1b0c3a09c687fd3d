"""The one place that checks parameters and builds the messages of validation errors.

Messages have the form ``"<Owner>.<name> must be <rule>, got <value>"``, e.g.
``"ANTSM.a must be in (1, 2), got 2.5"``, so a user can find the offending argument at once.
Validators return clean, read-only ``float64`` arrays so that the rest of the code can trust them.
"""

from __future__ import annotations

import difflib
import math
import numbers
from collections.abc import Iterable

import numpy as np

from .errors import ParameterError, ParameterTypeError, ShapeError

__all__ = [
    "fmt",
    "label",
    "check_number",
    "check_int",
    "check_bool",
    "check_per_joint",
    "check_array",
    "check_choice",
    "check_mass_matrix",
    "check_delay_samples",
    "MAX_DELAY_SAMPLES",
    "check_no_unknown",
    "closest",
    "reject",
]


def fmt(value) -> str:
    """Format a value for an error message: short, exact enough, and readable."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return repr(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return f"{float(value):g}"
    if isinstance(value, np.ndarray) or isinstance(value, list | tuple):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            return repr(value)
        if arr.ndim == 0:
            return f"{float(arr):g}"
        flat = ", ".join(fmt(float(x)) for x in arr.ravel()[:8])
        if arr.size > 8:
            flat += ", ..."
        if arr.ndim == 1:
            return f"[{flat}]"
        return f"array of shape {arr.shape} [{flat}]"
    return repr(value)


def label(owner: str, name: str) -> str:
    """``owner.name``, or just ``name`` when the owner is empty."""
    return f"{owner}.{name}" if owner else name


def _interval_text(lo, hi, lo_open, hi_open) -> str:
    if lo is not None and hi is not None:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        return f"in {left}{fmt(lo)}, {fmt(hi)}{right}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {fmt(lo)}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {fmt(hi)}"
    return "finite"


def _in_interval(x: np.ndarray, lo, hi, lo_open, hi_open) -> bool:
    ok = np.isfinite(x)
    if lo is not None:
        ok &= (x > lo) if lo_open else (x >= lo)
    if hi is not None:
        ok &= (x < hi) if hi_open else (x <= hi)
    return bool(np.all(ok))


def _scalar_in_interval(x: float, lo, hi, lo_open, hi_open) -> bool:
    """:func:`_in_interval` for one float, without numpy (checks run on hot paths)."""
    if not math.isfinite(x):
        return False
    if lo is not None and not (x > lo if lo_open else x >= lo):
        return False
    return hi is None or (x < hi if hi_open else x <= hi)


def _as_float_array(owner: str, name: str, value, what: str) -> np.ndarray:
    if isinstance(value, bool | str | bytes) or value is None:
        raise ParameterTypeError(
            f"{label(owner, name)} must be {what}, got {fmt(value)}",
            owner=owner, name=name, value=value,
        )
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterTypeError(
            f"{label(owner, name)} must be {what}, got {fmt(value)}",
            owner=owner, name=name, value=value,
        ) from None
    if arr.dtype == object:
        raise ParameterTypeError(
            f"{label(owner, name)} must be {what}, got {fmt(value)}",
            owner=owner, name=name, value=value,
        )
    return arr


def reject(owner: str, name: str, rule: str, value, exc=ParameterError):
    """Raise ``exc`` with the standard message ``"<owner>.<name> must <rule>, got <value>"``,
    for rules no ``check_*`` function covers (strictly increasing times, a table...)."""
    raise exc(f"{label(owner, name)} must {rule}, got {fmt(value)}",
              owner=owner, name=name, value=value)


def check_number(owner: str, name: str, value, *, lo=None, hi=None, lo_open=False,
                 hi_open=False) -> float:
    """A finite real scalar within the given bounds.

    Raises:
        ParameterTypeError: ``value`` is not a real number.
        ParameterError: ``value`` is NaN, infinite or out of range.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "fiu":
            value = value.item()
        else:
            raise ParameterTypeError(
                f"{label(owner, name)} must be a real number, got {fmt(value)}",
                owner=owner, name=name, value=value,
            )
    x = float(value)
    if not _scalar_in_interval(x, lo, hi, lo_open, hi_open):
        rule = _interval_text(lo, hi, lo_open, hi_open)
        if not math.isfinite(x):
            rule = f"finite and {rule}" if rule != "finite" else rule
        raise ParameterError(
            f"{label(owner, name)} must be {rule}, got {fmt(value)}",
            owner=owner, name=name, value=value,
        )
    return x


def check_int(owner: str, name: str, value, *, lo=None, hi=None) -> int:
    """A whole number (``int`` or integral numpy scalar) within ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ParameterTypeError(
            f"{label(owner, name)} must be an integer, got {fmt(value)}",
            owner=owner, name=name, value=value,
        )
    v = int(value)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ParameterError(
            f"{label(owner, name)} must be an integer {_interval_text(lo, hi, False, False)}, "
            f"got {v}",
            owner=owner, name=name, value=value,
        )
    return v


def check_bool(owner: str, name: str, value) -> bool:
    """A real ``bool`` (not 0/1, not a string)."""
    if not isinstance(value, bool | np.bool_):
        raise ParameterTypeError(
            f"{label(owner, name)} must be True or False, got {fmt(value)}",
            owner=owner, name=name, value=value,
        )
    return bool(value)


def check_per_joint(owner: str, name: str, value, n: int, *, lo=None, hi=None,
                    lo_open=False, hi_open=False) -> np.ndarray:
    """A per-joint gain: a scalar (broadcast to every joint) or a vector of length ``n``.

    Returns:
        A read-only float64 array of shape (n,).
    """
    arr = _as_float_array(owner, name, value, "a real number or a vector of real numbers")
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.shape != (n,):
        raise ShapeError(
            f"{label(owner, name)}: expected a scalar or shape ({n},), got shape {arr.shape}",
            owner=owner, name=name, value=value,
        )
    if not _in_interval(arr, lo, hi, lo_open, hi_open):
        raise ParameterError(
            f"{label(owner, name)} must be {_interval_text(lo, hi, lo_open, hi_open)}, "
            f"got {fmt(value)}",
            owner=owner, name=name, value=value,
        )
    arr = np.ascontiguousarray(arr)
    arr.setflags(write=False)
    return arr


def check_array(owner: str, name: str, value, shape: tuple, *, finite: bool = True) -> np.ndarray:
    """A float array of exactly ``shape`` (``None`` in ``shape`` matches any length)."""
    arr = _as_float_array(owner, name, value, "an array of real numbers")
    ok = arr.ndim == len(shape) and all(
        s is None or s == d for s, d in zip(shape, arr.shape, strict=False))
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape)
        want += ",)" if len(shape) == 1 else ")"
        raise ShapeError(
            f"{label(owner, name)}: expected shape {want}, got shape {arr.shape}",
            owner=owner, name=name, value=value,
        )
    if finite and not np.all(np.isfinite(arr)):
        raise ParameterError(
            f"{label(owner, name)} must contain only finite numbers, got {fmt(arr)}",
            owner=owner, name=name, value=value,
        )
    return np.ascontiguousarray(arr)


def closest(value: str, choices: Iterable[str]) -> str | None:
    """The valid choice closest to a misspelt ``value``, or None."""
    match = difflib.get_close_matches(str(value), list(choices), n=1, cutoff=0.5)
    return match[0] if match else None


def check_choice(owner: str, name: str, value, choices: Iterable[str]) -> str:
    """One of a fixed set of names; the error suggests the closest valid one."""
    choices = list(choices)
    if not isinstance(value, str):
        raise ParameterTypeError(
            f"{label(owner, name)} must be one of {', '.join(map(repr, choices))}, "
            f"got {fmt(value)}",
            owner=owner, name=name, value=value,
        )
    if value not in choices:
        hint = closest(value, choices)
        msg = (f"{label(owner, name)} must be one of {', '.join(map(repr, choices))}, "
               f"got {value!r}")
        if hint:
            msg += f" (did you mean {hint!r}?)"
        raise ParameterError(msg, owner=owner, name=name, value=value)
    return value


def check_no_unknown(owner: str, given: Iterable[str], allowed: Iterable[str],
                     what: str = "parameter") -> None:
    """Reject unknown keyword names, listing the valid ones and the closest match."""
    allowed = sorted(allowed)
    for key in given:
        if key not in allowed:
            hint = closest(key, allowed)
            msg = f"{owner}: unknown {what} {key!r}; valid: {', '.join(allowed)}"
            if hint:
                msg += f" (did you mean {hint!r}?)"
            raise ParameterError(msg, owner=owner, name=str(key), value=key)


def check_mass_matrix(owner: str, name: str, value, n: int) -> np.ndarray:
    """``M_bar``: a positive scalar, a positive per-joint vector or a symmetric positive definite
    ``(n, n)`` matrix. Returns a read-only ``(n, n)`` float64 matrix."""
    arr = _as_float_array(owner, name, value,
                          "a positive number, vector or symmetric positive definite matrix")
    if arr.ndim <= 1:
        vec = check_per_joint(owner, name, value, n, lo=0.0, lo_open=True)
        mat = np.diag(vec)
    elif arr.shape == (n, n):
        if not np.all(np.isfinite(arr)):
            raise ParameterError(
                f"{label(owner, name)} must contain only finite numbers, got {fmt(arr)}",
                owner=owner, name=name, value=value,
            )
        if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12):
            raise ParameterError(
                f"{label(owner, name)} must be symmetric, got {fmt(arr)}",
                owner=owner, name=name, value=value,
            )
        if np.linalg.eigvalsh(arr).min() <= 0.0:
            raise ParameterError(
                f"{label(owner, name)} must be positive definite, got eigenvalues "
                f"{fmt(np.linalg.eigvalsh(arr))}",
                owner=owner, name=name, value=value,
            )
        mat = 0.5 * (arr + arr.T)
    else:
        raise ShapeError(
            f"{label(owner, name)}: expected a scalar, shape ({n},) or shape ({n}, {n}), "
            f"got shape {arr.shape}",
            owner=owner, name=name, value=value,
        )
    mat = np.ascontiguousarray(mat)
    mat.setflags(write=False)
    return mat


#: Longest TDE delay, in samples, a controller accepts: eq. (4) assumes the dynamics barely change
#: over ``L``; ten samples already put a ten-sample lag into the loop, and a larger count is
#: almost always a delay given in samples where seconds were meant.
MAX_DELAY_SAMPLES = 10


def check_delay_samples(owner: str, L, dt: float) -> int:
    """The TDE delay ``L`` [s] as a whole number ``m`` of sample periods ``dt`` [s],
    ``1 <= m <= MAX_DELAY_SAMPLES``."""
    L = check_number(owner, "L", L, lo=0.0, lo_open=True)
    m = round(L / dt)
    if m < 1 or abs(m * dt - L) > 1e-9 * max(1.0, L):
        raise ParameterError(
            f"{label(owner, 'L')} must be a whole number >= 1 of sample periods "
            f"(dt = {fmt(dt)} s), got {fmt(L)} s",
            owner=owner, name="L", value=L,
        )
    if m > MAX_DELAY_SAMPLES:
        raise ParameterError(
            f"{label(owner, 'L')} is in seconds and must be at most {MAX_DELAY_SAMPLES} sample "
            f"periods ({fmt(MAX_DELAY_SAMPLES * dt)} s at dt = {fmt(dt)} s), got {fmt(L)} s "
            f"({m} samples)", owner=owner, name="L", value=L,
        )
    return int(m)

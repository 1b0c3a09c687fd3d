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
    "check_flags",
    "check_choice",
    "check_mass_matrix",
    "check_delay_samples",
    "MAX_DELAY_SAMPLES",
    "check_no_unknown",
    "closest",
    "reject",
    "MAX_JOINTS",
    "MAX_SUBSTEPS",
    "MAX_RUN_BYTES",
    "FLOAT64_RANGE",
    "check_joints",
    "check_substeps",
    "check_sample_count",
    "check_memory",
]

#: Bounds on sizes and counts, checked before anything is allocated or compiled, so that an
#: absurd value is a ParameterError naming it rather than a MemoryError, an OverflowError or a
#: run that silently does nothing. Each is far beyond any robot or study tdcontrol is used for.
MAX_JOINTS = 1000  # a dense M_bar of 1000 x 1000 is 8 MB
MAX_SUBSTEPS = 10_000  # RK4 steps per control sample
MAX_RUN_BYTES = 4 * 2**30  # arrays one simulation (or one batch) preallocates
#: How a message states the range of numbers that convert to float64.
FLOAT64_RANGE = "within the float64 range (magnitude < 1.8e308)"


def fmt(value) -> str:
    """Format a value for an error message: short, exact enough, and readable (never raises)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return _short(repr(value))
    if isinstance(value, numbers.Integral):
        text = str(int(value)) if abs(int(value)) < 10**20 else f"{float(value):g}" \
            if abs(int(value)) < 10**300 else f"an integer of {len(str(abs(int(value))))} digits"
        return text
    if isinstance(value, numbers.Real):
        return f"{float(value):g}"
    if isinstance(value, np.ndarray) or isinstance(value, list | tuple):
        try:
            raw = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=object)
            if not _all_real(raw):
                return _short(repr(value))
            arr = raw.astype(float)
        except (TypeError, ValueError, OverflowError):
            return _short(repr(value))
        if arr.ndim == 0:
            return f"{float(arr):g}"
        flat = ", ".join(fmt(float(x)) for x in arr.ravel()[:8])
        if arr.size > 8:
            flat += ", ..."
        if arr.ndim == 1:
            return f"[{flat}]"
        return f"array of shape {arr.shape} [{flat}]"
    return _short(repr(value))


def _all_real(raw: np.ndarray) -> bool:
    """Whether every element of ``raw`` is a real number (bools, strings, complex excluded)."""
    kind = raw.dtype.kind
    if kind != "O":
        return kind in "fiu"
    items = raw.ravel().tolist() if raw.ndim else [raw.item()]
    return all(isinstance(x, numbers.Real) and not isinstance(x, bool | np.bool_) for x in items)


def _exact_float64(arr: np.ndarray) -> np.ndarray:
    """float64 values of a numeric array; a float16/float32 value is read as the shortest
    decimal that rounds to it (``np.float32(0.001)`` -> ``0.001``, not ``0.00100000005``), which
    is the number its writer meant."""
    if arr.dtype.kind == "f" and arr.dtype.itemsize < 8:
        return arr.astype(str).astype(float)
    return np.array(arr, dtype=float)


def _short(text: str, limit: int = 200) -> str:
    """``text`` cut to ``limit`` characters, so that a huge value cannot flood a message."""
    return text if len(text) <= limit else text[:limit - 3] + "..."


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
    """``value`` as a float64 array, refusing what a float cast would silently change: complex
    numbers (the imaginary part would be dropped), bools and numeric strings inside arrays
    (the scalar forms are refused too), and float types narrower than float64, whose values
    are not the decimals the user wrote."""

    def refuse():
        raise ParameterTypeError(
            f"{label(owner, name)} must be {what}, got {fmt(value)}",
            owner=owner, name=name, value=value,
        ) from None

    if isinstance(value, bool | str | bytes) or value is None:
        refuse()
    if isinstance(value, np.ndarray):
        raw = value
    else:
        # As objects first, so that a bool, a string or a complex number inside a list is seen
        # as what it is rather than cast along with its neighbours.
        try:
            raw = np.asarray(value, dtype=object)
        except (TypeError, ValueError):
            refuse()
    if not _all_real(raw):
        refuse()
    try:
        arr = _exact_float64(raw)
    except OverflowError:
        raise ParameterError(
            f"{label(owner, name)} must hold numbers {FLOAT64_RANGE}, got {fmt(value)}",
            owner=owner, name=name, value=value,
        ) from None
    except (TypeError, ValueError):
        refuse()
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
            value = value[()]
        else:
            raise ParameterTypeError(
                f"{label(owner, name)} must be a real number, got {fmt(value)}",
                owner=owner, name=name, value=value,
            )
    try:
        x = float(_exact_float64(np.asarray(value))) if isinstance(value, np.floating) \
            else float(value)
    except OverflowError:  # an int beyond the float range, such as 10**400
        x = math.inf if value > 0 else -math.inf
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
            f"got {fmt(v)}",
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


def frozen(arr: np.ndarray) -> np.ndarray:
    """``arr`` as a C-contiguous, read-only float64 array (the same array when it already is
    one, now read-only)."""
    arr = np.ascontiguousarray(arr, dtype=float)
    arr.setflags(write=False)
    return arr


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
    return frozen(arr)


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


def check_flags(owner: str, name: str, value, shape: tuple) -> np.ndarray:
    """A boolean array of exactly ``shape`` (``None`` matches any length): bools, numpy bools,
    or the numbers 0 and 1 (a mask written as numbers)."""
    raw = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=object)
    items = raw.ravel().tolist() if raw.ndim else [raw.item()]
    if not all(isinstance(x, bool | np.bool_) or (isinstance(x, numbers.Real) and x in (0, 1))
               for x in items):
        raise ParameterTypeError(f"{label(owner, name)} must be an array of True/False, got "
                                 f"{fmt(value)}", owner=owner, name=name, value=value)
    arr = np.array(raw, dtype=bool)
    if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape,
                                                                              strict=False)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape)
        want += ",)" if len(shape) == 1 else ")"
        raise ShapeError(f"{label(owner, name)}: expected shape {want}, got shape {arr.shape}",
                         owner=owner, name=name, value=value)
    return arr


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
    return frozen(mat)


#: Longest TDE delay, in samples, a controller accepts: eq. (4) assumes the dynamics barely change
#: over ``L``; ten samples already put a ten-sample lag into the loop, and a larger count is
#: almost always a delay given in samples where seconds were meant.
MAX_DELAY_SAMPLES = 10


def check_delay_samples(owner: str, L, dt: float) -> int:
    """The TDE delay ``L`` [s] as a whole number ``m`` of sample periods ``dt`` [s],
    ``1 <= m <= MAX_DELAY_SAMPLES``."""
    L = check_number(owner, "L", L, lo=0.0, lo_open=True)
    ratio = L / dt
    if not ratio <= MAX_DELAY_SAMPLES + 0.5:
        # Before rounding: L = 1e300 with dt = 1e-300 is an infinite ratio, which round()
        # would turn into an OverflowError.
        raise ParameterError(
            f"{label(owner, 'L')} is in seconds and must be at most {MAX_DELAY_SAMPLES} sample "
            f"periods ({fmt(MAX_DELAY_SAMPLES * dt)} s at dt = {fmt(dt)} s), got {fmt(L)} s "
            f"({fmt(ratio)} samples)", owner=owner, name="L", value=L,
        )
    m = round(ratio)
    if m < 1 or abs(m * dt - L) > 1e-9 * max(1.0, L):
        raise ParameterError(
            f"{label(owner, 'L')} must be a whole number >= 1 of sample periods "
            f"(dt = {fmt(dt)} s), got {fmt(L)} s",
            owner=owner, name="L", value=L,
        )
    return int(m)


def check_joints(owner: str, n) -> int:
    """A number of joints: an integer in ``[1, MAX_JOINTS]``."""
    return check_int(owner, "n", n, lo=1, hi=MAX_JOINTS)


def check_substeps(owner: str, substeps) -> int:
    """RK4 steps per control sample: an integer in ``[1, MAX_SUBSTEPS]``."""
    return check_int(owner, "substeps", substeps, lo=1, hi=MAX_SUBSTEPS)


def check_sample_count(owner: str, duration, dt: float) -> int:
    """``duration`` [s] as a whole number ``N >= 1`` of sample periods ``dt`` [s]: the run's
    number of steps (it has ``N + 1`` samples).

    The ratio is bounded before it is rounded, so that ``duration=1e300`` is refused here
    rather than by the allocation it would ask for (see :func:`check_memory` for the bound on
    what the run allocates).
    """
    duration = check_number(owner, "duration", duration, lo=0.0, lo_open=True)
    ratio = duration / dt
    # 2**53: beyond it a float no longer counts samples exactly.
    steps = round(ratio) if ratio < 2.0**53 else -1
    if steps < 1 or abs(steps * dt - duration) > 1e-9 * max(1.0, duration):
        if steps < 0:
            rule = f"at most 2**53 samples (dt = {fmt(dt)} s)"
        else:
            rule = f"a whole number >= 1 of samples (dt = {fmt(dt)} s)"
        raise ParameterError(f"{label(owner, 'duration')} must be {rule}, got {fmt(duration)}",
                             owner=owner, name="duration", value=duration)
    return int(steps)


def check_memory(owner: str, name: str, value, n_bytes: float, what: str, fix: str) -> None:
    """Refuse a request whose arrays would exceed :data:`MAX_RUN_BYTES`, before allocating.

    Args:
        owner, name, value: the parameter that sets the size, for the message.
        n_bytes: what would be allocated [bytes].
        what: how the size arises ("1e+09 samples x 2 joints").
        fix: how to make it smaller ("shorten duration or raise dt").
    """
    if n_bytes > MAX_RUN_BYTES:
        raise ParameterError(
            f"{label(owner, name)} = {fmt(value)} needs {n_bytes / 2**30:.3g} GiB of arrays "
            f"({what}), more than the limit of {MAX_RUN_BYTES / 2**30:g} GiB; {fix}",
            owner=owner, name=name, value=value,
        )

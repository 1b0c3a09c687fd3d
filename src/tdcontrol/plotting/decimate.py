"""Min/max decimation of long time series for drawing.

A 15 s run logged at 1 kHz has 15 001 samples per signal, several times the pixel columns of
a figure panel. Drawing every sample costs time and changes nothing visible: inside one pixel
column the line covers the range between the smallest and the largest sample. This module keeps,
in each of ``columns`` equal-width time columns, the first and last sample (so the line joins
its neighbours where it did) and the smallest and largest sample (so the drawn envelope is the
full one), in time order.
"""

from __future__ import annotations

import numpy as np

from .. import _validate as v

__all__ = ["minmax_indices", "decimate"]

_OWNER = "decimate"


def minmax_indices(t, y, columns: int) -> np.ndarray:
    """Indices of the samples to draw: per column the first, last, smallest and largest.

    Args:
        t: sample times [s], shape (N,), non-decreasing.
        y: the signal, shape (N,). NaN samples are all kept (they break the line where they
            are).
        columns: how many equal-width columns split ``[t[0], t[-1]]`` (for instance the pixel
            width of the plot, or more), >= 1.

    Returns:
        Sorted unique indices into ``t`` and ``y`` (all of them when ``N <= 4 columns``).

    Raises:
        ShapeError: ``t`` and ``y`` are not 1-D arrays of the same length.
        ParameterError: ``columns`` is not a whole number >= 1.
    """
    columns = v.check_int(_OWNER, "columns", columns, lo=1)
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or y.shape != t.shape:
        raise v.ShapeError(f"{_OWNER}: t and y must be 1-D arrays of the same length, got "
                           f"shapes {t.shape} and {y.shape}", owner=_OWNER, name="y", value=y)
    n = t.shape[0]
    if n <= 4 * columns:
        return np.arange(n)
    span = t[-1] - t[0]
    col = np.zeros(n, dtype=np.int64) if not span > 0 else np.minimum(
        ((t - t[0]) * (columns / span)).astype(np.int64), columns - 1)
    starts = np.concatenate(([0], np.flatnonzero(np.diff(col)) + 1))
    ends = np.concatenate((starts[1:], [n])) - 1
    lengths = ends - starts + 1
    index = np.arange(n)
    finite = np.isfinite(y)
    # The extremes of each column ignoring NaN (a column of only NaN keeps its NaN below).
    lo = np.fmin.reduceat(y, starts)
    hi = np.fmax.reduceat(y, starts)
    first_lo = np.minimum.reduceat(np.where(y == np.repeat(lo, lengths), index, n), starts)
    first_hi = np.minimum.reduceat(np.where(y == np.repeat(hi, lengths), index, n), starts)
    keep = np.concatenate((starts, ends, first_lo, first_hi, index[~finite]))
    return np.unique(keep[keep < n])


def decimate(t, y, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` restricted to :func:`minmax_indices`: the same line at the resolution of
    ``columns`` columns."""
    keep = minmax_indices(t, y, columns)
    return np.asarray(t, dtype=float)[keep], np.asarray(y, dtype=float)[keep]

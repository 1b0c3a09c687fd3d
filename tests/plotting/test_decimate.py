"""Min/max decimation for drawing: every column's extremes and ends are kept."""

from __future__ import annotations

import numpy as np
import pytest

from tdcontrol.errors import ParameterError, ShapeError
from tdcontrol.plotting.decimate import decimate, minmax_indices


def _columns(t, columns):
    return np.minimum(((t - t[0]) * (columns / (t[-1] - t[0]))).astype(int), columns - 1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_decimated_line_keeps_every_columns_extremes_and_ends(seed):
    rng = np.random.default_rng(seed)
    t = np.arange(15001) * 1e-3
    y = np.sin(3.0 * t) + rng.normal(scale=0.3, size=t.shape)
    y[rng.integers(0, t.size, 5)] += 10.0  # isolated spikes must survive
    columns = 600
    keep = minmax_indices(t, y, columns)
    assert np.all(np.diff(keep) > 0)  # sorted, unique
    assert keep.size <= 4 * columns and keep.size < t.size
    col, col_kept = _columns(t, columns), _columns(t[keep], columns)
    for c in range(columns):
        mine, full = y[keep][col_kept == c], y[col == c]
        assert mine.max() == full.max() and mine.min() == full.min()
        idx = np.flatnonzero(col == c)
        assert idx[0] in keep and idx[-1] in keep
    td, yd = decimate(t, y, columns)
    assert np.array_equal(td, t[keep]) and np.array_equal(yd, y[keep])


def test_nan_samples_are_kept_and_short_series_untouched():
    t = np.linspace(0.0, 1.0, 1001)
    y = np.cos(t)
    y[500:520] = np.nan
    keep = minmax_indices(t, y, 50)
    assert set(range(500, 520)) <= set(keep.tolist())
    assert np.array_equal(minmax_indices(t[:40], y[:40], 10), np.arange(40))


def test_bad_arguments_raise_typed_errors():
    with pytest.raises(ShapeError, match=r"decimate: t and y must be 1-D arrays of the same "
                                         r"length, got shapes \(3,\) and \(2,\)"):
        minmax_indices([0.0, 1.0, 2.0], [0.0, 1.0], 10)
    with pytest.raises(ParameterError, match=r"decimate.columns must be an integer >= 1, got 0"):
        minmax_indices([0.0, 1.0], [0.0, 1.0], 0)

"""Compact text for reprs: a per-joint array whose joints agree prints as one number, a long
one as its first values, so that ``repr`` of a controller, a plant or a result stays a few
lines whatever the number of joints."""

from __future__ import annotations

import numpy as np

__all__ = ["value", "fields"]


def value(x, max_items: int = 4) -> str:
    """``x`` in a few characters: ``0.05`` for ``[0.05, 0.05]``, ``[1, 2, 3, ...]`` (7 values)
    for a long vector, ``'sat'`` for a string; numbers in ``%g``."""
    if x is None or isinstance(x, (bool, str)):
        return repr(x)
    arr = np.asarray(x)
    if arr.dtype.kind not in "biuf":
        return repr(x)
    if arr.ndim == 0:
        return f"{float(arr):.4g}"
    flat = arr.ravel()
    if flat.size and np.all(flat == flat[0]):
        text = f"{float(flat[0]):.4g}"
        return text if arr.ndim == 1 else f"{text} (shape {arr.shape})"
    if arr.ndim == 2 and np.array_equal(arr, np.diag(np.diag(arr))):
        return f"diag{value(np.diag(arr), max_items)}"
    shown = ", ".join(f"{float(v):.4g}" for v in flat[:max_items])
    more = f", ... ({flat.size} values)" if flat.size > max_items else ""
    return f"[{shown}{more}]"


def fields(items: dict, width: int = 96, indent: int = 4) -> str:
    """``k=v`` pairs joined by ", ", wrapped at ``width`` columns with ``indent`` spaces."""
    parts = [f"{k}={value(v)}" for k, v in items.items()]
    lines, line = [], ""
    for part in parts:
        if line and len(line) + len(part) + 2 > width - indent:
            lines.append(line + ",")
            line = part
        else:
            line = f"{line}, {part}" if line else part
    lines.append(line)
    return ("\n" + " " * indent).join(lines)

"""Why a simulated run stopped: one status code, with its text and unit, for every loop.

The compiled loops (the fused loop, the SIMD lanes, the MuJoCo loop) and the stepping loop
write :class:`RunStatus` codes as plain integers into their ``status`` arrays (numba reads the
module-level integers of :mod:`tdcontrol.simulation._loop`); :func:`divergence_message` turns
a code into the ``Result.message`` that every path reports.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

__all__ = ["RunStatus", "divergence_message"]


class RunStatus(IntEnum):
    """Status code of a run, with what it means (:attr:`text`) and the unit of the value that
    tripped it (:attr:`unit`, empty where there is none).

    >>> RunStatus.POSITION_BOUND.text
    'position exceeds the bound'
    """

    OK = 0
    NONFINITE_STATE = 1
    POSITION_BOUND = 2
    VELOCITY_BOUND = 3
    TORQUE_BOUND = 4
    SINGULAR_MASS = 5
    BAD_MEASUREMENT = 6

    @property
    def text(self) -> str:
        return _TEXT[self]

    @property
    def unit(self) -> str:
        return _UNIT.get(self, "")


_TEXT = {
    RunStatus.OK: "ok",
    RunStatus.NONFINITE_STATE: "state became non-finite",
    RunStatus.POSITION_BOUND: "position exceeds the bound",
    RunStatus.VELOCITY_BOUND: "velocity exceeds the bound",
    RunStatus.TORQUE_BOUND: "torque is non-finite or exceeds the bound",
    RunStatus.SINGULAR_MASS: "mass matrix is not positive definite",
    RunStatus.BAD_MEASUREMENT: "measurement is not finite",
}
_UNIT = {RunStatus.POSITION_BOUND: "rad", RunStatus.VELOCITY_BOUND: "rad/s",
         RunStatus.TORQUE_BOUND: "N m"}


def divergence_message(code: int, k: int, joint: int, value: float, n_done: int,
                       t: np.ndarray) -> str:
    """``Result.message`` of a run that stopped with status ``code`` at sample ``k``: when,
    which joint (``-1``: none), what and the value, and how many samples were kept."""
    where = f"t = {t[min(k, len(t) - 1)]:.6g} s"
    try:
        status = RunStatus(code)
        what, unit = status.text, status.unit
    except ValueError:
        what, unit = f"status {code}", ""
    if joint >= 0:
        text = (f"diverged at {where}: joint {joint + 1} {what} "
                f"(value {value:.6g}{' ' + unit if unit else ''})")
    else:
        text = f"diverged at {where}: {what}"
    return text + f"; kept the {n_done} samples before"

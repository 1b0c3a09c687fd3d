"""Disturbance torques and measurement-noise models.

Disturbances enter the plant as ``tau_d`` in eq. (1): ``M ddq + C dq + G + Fr + tau_d = tau``.
They are evaluated at every stage of the integrator (RK4: the start, middle and end of each
substep). Sinusoids and steps are evaluated inside the compiled loop from their parameters; a
user callable is sampled on the grid of stage times before the loop starts, so no Python runs
on the hot path.

Noise is Gaussian, one fresh draw per control sample, from a seeded ``numpy.random.Generator``.
Where it enters (docs/reproduction.md, item 7) is a named variant:

* ``"A"``: added to the position that forms ``e``; velocity and acceleration are computed from
  the clean position (a separate clean sensor);
* ``"B"``: added to the position measurement and propagated through the backward differences
  (an encoder-only robot).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from . import _validate as v
from .errors import ParameterTypeError

__all__ = [
    "Disturbance",
    "SineDisturbance",
    "StepDisturbance",
    "SumDisturbance",
    "CallableDisturbance",
    "MeasurementNoise",
    "NOISE_VARIANTS",
]

NOISE_VARIANTS = ("A", "B")


def _scalar_or_vector(owner: str, name: str, value, **bounds) -> np.ndarray:
    """A validated scalar (kept 0-d, applied to every joint) or per-joint vector; its length is
    checked against the number of joints when the plant is known (:meth:`kernel_spec`)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None  # not numeric: the validator below reports the type
    if arr is not None and arr.ndim == 0:
        return np.asarray(v.check_per_joint(owner, name, value, 1, **bounds)).reshape(())
    n = arr.shape[0] if arr is not None and arr.ndim == 1 and arr.size else 1
    return np.asarray(v.check_per_joint(owner, name, value, n, **bounds))


class KernelDisturbance:
    """Parameter arrays the compiled loop evaluates: ``sum_k amp sin(omega t + phase)`` plus
    ``sum_j value_j [t >= time_j]`` plus a table sampled at the stage times."""

    def __init__(self, n: int):
        self.amp = np.zeros((0, n))
        self.omega = np.zeros((0, n))
        self.phase = np.zeros((0, n))
        self.step_time = np.zeros(0)
        self.step_value = np.zeros((0, n))
        self.table = np.zeros((0, n))

    def on_grid(self, t: np.ndarray, table_rows: np.ndarray | None = None) -> np.ndarray:
        """``tau_d`` [N m] at the times ``t`` [s], shape (len(t), n), vectorised; ``table_rows``
        are the rows of :attr:`table` (stage indices) that belong to those times."""
        t = np.asarray(t, dtype=float)[:, None]
        out = np.zeros((t.shape[0], self.amp.shape[1]))
        for amp, omega, phase in zip(self.amp, self.omega, self.phase, strict=True):
            out += amp * np.sin(omega * t + phase)
        for time, value in zip(self.step_time, self.step_value, strict=True):
            out += np.where(t >= time, value, 0.0)
        if self.table.shape[0]:
            out += self.table[table_rows]
        return out


class Disturbance(ABC):
    """A disturbance torque ``tau_d(t)`` [N m] on every joint."""

    @abstractmethod
    def __call__(self, t: float) -> np.ndarray | float:
        """``tau_d`` at time ``t`` [s]: a scalar (same on every joint) or shape (n,)."""

    @abstractmethod
    def _add_to(self, spec: KernelDisturbance, n: int, stage_times: np.ndarray) -> None:
        """Append this disturbance's terms to the compiled-loop description."""

    def to_dict(self) -> dict:
        """A JSON-able description, recorded in a run's settings."""
        return {"kind": type(self).__name__}

    @property
    def needs_stage_grid(self) -> bool:
        """Whether :meth:`kernel_spec` samples this disturbance on the stage-time grid (only
        user callables do; sines and steps are evaluated from their parameters)."""
        return False

    def __add__(self, other: Disturbance) -> SumDisturbance:
        if not isinstance(other, Disturbance):
            return NotImplemented
        return SumDisturbance(self, other)

    def evaluate(self, t: float, n: int) -> np.ndarray:
        """``tau_d(t)`` as a float array of shape (n,)."""
        value = np.asarray(self(t), dtype=float)
        if value.shape == (n,):  # the common case, without broadcast_to's cost (the stepping
            return value.copy()  # loop evaluates it at every inner RK stage)
        return np.broadcast_to(value, (n,)).copy()

    def kernel_spec(self, n: int, stage_times: np.ndarray) -> KernelDisturbance:
        """The arrays of :class:`KernelDisturbance` for ``n`` joints; ``stage_times`` [s] is the
        grid on which callables are sampled (every half substep)."""
        spec = KernelDisturbance(n)
        self._add_to(spec, n, stage_times)
        return spec


class SineDisturbance(Disturbance):
    """``tau_d = amplitude sin(2 pi frequency t + phase) + offset`` [N m].

    The paper's disturbance, ``sin(pi t)`` N m on both joints, is ``SineDisturbance(1.0, 0.5)``.

    Args:
        amplitude: [N m], scalar or per joint.
        frequency: [Hz], >= 0, scalar or per joint.
        phase: [rad], scalar or per joint.
    """

    def __init__(self, amplitude=1.0, frequency=0.5, phase=0.0):
        own = "SineDisturbance"
        self.amplitude = _scalar_or_vector(own, "amplitude", amplitude)
        self.frequency = _scalar_or_vector(own, "frequency", frequency, lo=0.0)
        self.phase = _scalar_or_vector(own, "phase", phase)

    def __call__(self, t):
        return self.amplitude * np.sin(2.0 * math.pi * self.frequency * t + self.phase)

    def _add_to(self, spec, n, stage_times):
        own = "SineDisturbance"
        amp = v.check_per_joint(own, "amplitude", self.amplitude, n)
        omega = 2.0 * math.pi * v.check_per_joint(own, "frequency", self.frequency, n)
        phase = v.check_per_joint(own, "phase", self.phase, n)
        spec.amp = np.vstack([spec.amp, amp])
        spec.omega = np.vstack([spec.omega, omega])
        spec.phase = np.vstack([spec.phase, phase])

    def to_dict(self):
        return {"kind": "sine", "amplitude": self.amplitude.tolist(),
                "frequency": self.frequency.tolist(), "phase": self.phase.tolist()}


class StepDisturbance(Disturbance):
    """``tau_d = value`` [N m] for ``t >= time`` [s], zero before."""

    def __init__(self, time, value):
        own = "StepDisturbance"
        self.time = v.check_number(own, "time", time)
        self.value = _scalar_or_vector(own, "value", value)

    def __call__(self, t):
        return self.value * (1.0 if t >= self.time else 0.0)

    def _add_to(self, spec, n, stage_times):
        value = v.check_per_joint("StepDisturbance", "value", self.value, n)
        spec.step_time = np.append(spec.step_time, self.time)
        spec.step_value = np.vstack([spec.step_value, value])

    def to_dict(self):
        return {"kind": "step", "time": self.time, "value": self.value.tolist()}


class SumDisturbance(Disturbance):
    """The sum of several disturbances (also built by ``a + b``)."""

    def __init__(self, *parts: Disturbance):
        for i, part in enumerate(parts):
            if not isinstance(part, Disturbance):
                raise ParameterTypeError(
                    f"SumDisturbance.parts[{i}] must be a Disturbance, got {v.fmt(part)}",
                    owner="SumDisturbance", name="parts", value=part)
        self.parts = tuple(parts)

    def __call__(self, t):
        return sum((part(t) for part in self.parts), 0.0)

    def _add_to(self, spec, n, stage_times):
        for part in self.parts:
            part._add_to(spec, n, stage_times)

    @property
    def needs_stage_grid(self) -> bool:
        return any(part.needs_stage_grid for part in self.parts)

    def to_dict(self):
        return {"kind": "sum", "parts": [p.to_dict() for p in self.parts]}


class CallableDisturbance(Disturbance):
    """A user function ``func(t) -> tau_d`` [N m] (scalar or shape (n,)).

    It is called once per integrator stage time before the loop runs, and the compiled loop
    reads those samples, so the function must depend on time only (not on the state).
    """

    def __init__(self, func: Callable[[float], np.ndarray | float], name: str | None = None):
        if not callable(func):
            raise ParameterTypeError(
                f"CallableDisturbance.func must be callable, got {v.fmt(func)}",
                owner="CallableDisturbance", name="func", value=func)
        self.func = func
        self.name = name or getattr(func, "__name__", "callable")

    def __call__(self, t):
        return self.func(t)

    @property
    def needs_stage_grid(self) -> bool:
        return True

    def _add_to(self, spec, n, stage_times):
        table = np.empty((stage_times.shape[0], n))
        for i, t in enumerate(stage_times):
            # Validated as returned: a string, a bool or a complex number is refused by name
            # instead of escaping as a float cast's ValueError or losing its imaginary part.
            value = self.func(float(t))
            if np.ndim(value) == 0:
                value = np.full(n, v.check_number("CallableDisturbance", "func(t)", value))
            table[i] = v.check_array("CallableDisturbance", "func(t)", value, (n,))
        if spec.table.shape[0]:
            table += spec.table
        spec.table = table

    def to_dict(self):
        return {"kind": "callable", "name": self.name}


class MeasurementNoise:
    """Gaussian position-measurement noise, a new draw every control sample.

    Args:
        sigma: standard deviation [rad], scalar or per joint, >= 0.
        variant: ``"A"`` (noise only in ``e``; derivatives from a clean sensor) or ``"B"``
            (noise through the backward differences); see the module docstring.
    """

    def __init__(self, sigma, variant: str = "A"):
        self.sigma = _scalar_or_vector("MeasurementNoise", "sigma", sigma, lo=0.0)
        self.variant = v.check_choice("MeasurementNoise", "variant", variant, NOISE_VARIANTS)

    @classmethod
    def band_limited(cls, power, sample_time, variant: str = "A") -> MeasurementNoise:
        """Simulink's band-limited white noise of ``power`` [rad^2 s] sampled every
        ``sample_time`` [s]: Gaussian with

        .. math:: \\sigma = \\sqrt{P / T_s}

        (the paper's case 2: ``P = 1e-8``, ``T_s = 1 ms``, so ``sigma = 3.16e-3`` rad).
        """
        power = v.check_number("MeasurementNoise", "power", power, lo=0.0)
        ts = v.check_number("MeasurementNoise", "sample_time", sample_time, lo=0.0, lo_open=True)
        return cls(math.sqrt(power / ts), variant)

    def sample(self, rng: np.random.Generator, n_samples: int, n: int) -> np.ndarray:
        """Noise for ``n_samples`` control samples: shape (n_samples, n) [rad]."""
        sigma = v.check_per_joint("MeasurementNoise", "sigma", self.sigma, n)
        return rng.standard_normal((n_samples, n)) * sigma

    def to_dict(self) -> dict:
        return {"sigma": self.sigma.tolist(), "variant": self.variant}

    def __repr__(self):
        return f"MeasurementNoise(sigma={self.sigma.tolist()}, variant={self.variant!r})"

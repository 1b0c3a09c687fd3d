"""The typed settings of the cases: frozen dataclasses, one per case family, instead of
settings dicts.

* :class:`PaperSettings`: the run settings of a paper case (:func:`tdcontrol.cases.paper.
  case_settings`), also those of the paper's arm in Cartesian space;
* :class:`ScenarioSettings`: the run, plant, nominal-model and gain-rule settings of a robot
  scenario (:func:`tdcontrol.cases.scenarios.scenario_settings`), also the base of
  ``panda-circle``.

>>> from tdcontrol.cases import paper
>>> s = paper.case_settings(2)
>>> s.duration, s.noise_variant, round(s.noise_sigma, 6)
(15.0, 'A', 0.003162)
>>> s.replace(noise_variant="B").noise_variant
'B'
>>> s["duration"]                          # a read-only mapping view, as the dicts had
15.0

Every settings object is frozen (a new one comes from :meth:`~_Settings.replace`) and is also a
read-only mapping over its setting names, so ``s["noise_variant"]``, ``dict(s)`` and
``**s`` keep working; :meth:`~_Settings.as_dict` gives the JSON-able form (per-joint values as
lists). The loop delays (``measurement_delay``, ``actuation_delay``, counts of samples, the
names :func:`tdcontrol.simulate` takes) are None unless given and then absent from the mapping
view, as they were absent from the dicts.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from .. import _validate as v
from ..errors import ParameterError
from ..simulation.closed_loop import DELAY_NAMES

__all__ = ["PaperSettings", "ScenarioSettings", "DELAYS"]

#: The loop delays [samples] a settings object may carry (:func:`tdcontrol.simulate`'s names).
DELAYS = DELAY_NAMES


class _Settings(Mapping):
    """What every settings dataclass shares: the mapping view, :meth:`as_dict`,
    :meth:`replace` and :attr:`delays`."""

    #: Fields that are context, not settings (absent from the mapping view, fixed by replace).
    _CONTEXT: ClassVar[tuple[str, ...]] = ()
    #: Fields stored as tuples that the mapping view gives as lists (per-joint values).
    _LISTS: ClassVar[tuple[str, ...]] = ()

    # -- the mapping view ----------------------------------------------------------------------
    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Every setting's name, in the order of the mapping view."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.name not in cls._CONTEXT)

    def _keys(self) -> tuple[str, ...]:
        return tuple(k for k in self.names()
                     if not (k in DELAYS and getattr(self, k) is None))

    def _value(self, key: str):
        val = getattr(self, key)
        return list(val) if key in self._LISTS and isinstance(val, tuple) else val

    def __getitem__(self, key: str):
        if key not in self._keys():
            raise KeyError(key)
        return self._value(key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._keys())

    def __len__(self) -> int:
        return len(self._keys())

    def as_dict(self) -> dict[str, Any]:
        """The settings as a plain dict, in field order (per-joint values as lists; the delays
        only when given): what the settings dicts were."""
        return {k: self._value(k) for k in self._keys()}

    @property
    def delays(self) -> dict[str, int]:
        """The loop delays [samples] that were given, as keyword arguments of
        :func:`tdcontrol.simulate` (empty when none was)."""
        return {k: getattr(self, k) for k in DELAYS if getattr(self, k) is not None}

    # -- new settings --------------------------------------------------------------------------
    def replace(self, **overrides):
        """These settings with ``overrides`` (setting names, as the case's run takes them).

        Raises:
            ParameterError: an unknown setting (naming it, its value and the valid names), or
                a value the family checks out of range.
        """
        owner = f"{type(self).__name__}.replace"
        allowed = self.names()
        for key, val in overrides.items():
            if key not in allowed:
                hint = v.closest(key, allowed)
                msg = (f"{owner}: unknown setting {key!r} (given {v.fmt(val)}); valid: "
                       f"{', '.join(allowed)}")
                if hint:
                    msg += f" (did you mean {hint!r}?)"
                raise ParameterError(msg, owner=owner, name=str(key), value=val)
        return self._rebuild(owner, {**self.as_dict(), **overrides})

    def _rebuild(self, owner: str, values: dict):
        context = {k: getattr(self, k) for k in self._CONTEXT}
        return type(self)._make(owner, values, **context)

    @classmethod
    def _make(cls, owner: str, values: Mapping, **context):  # pragma: no cover - abstract
        raise NotImplementedError


def _tuple(x):
    return tuple(x) if isinstance(x, list) else x


@dataclass(frozen=True)
class PaperSettings(_Settings):
    """The run settings of a paper case (section 4 and ``docs/reproduction.md``), after the
    overrides: everything :func:`tdcontrol.cases.paper.run` needs besides the controller and
    the arm. Values are kept as given; the run checks them (:func:`tdcontrol.simulate`).

    Attributes:
        duration: length of the run [s] (the paper: 15 s, 16 s for case 3).
        dt: sample period of the controller [s] (1 ms).
        substeps: RK4 steps of the plant per sample (10).
        seed: seed of the measurement noise (>= 0).
        noise_variant: where the noise enters: ``"A"`` (the error only) or ``"B"`` (also the
            backward differences).
        noise_sigma: standard deviation of the position noise [rad] per sample (case 2:
            ``sqrt(1e-8 / 1e-3)``; 0: none).
        velocity: ``"difference"`` (backward differences) or ``"measured"``.
        disturbance_amplitude: ``A`` of ``tau_d = A sin(2 pi f t + phase)`` [N m], scalar or
            per joint.
        disturbance_frequency: ``f`` [Hz].
        disturbance_phase: ``phase`` [rad].
        measurement_delay: delay of the measurement [samples], or None (none).
        actuation_delay: delay of the torque [samples], or None (none).
    """

    duration: float
    dt: float = 1e-3
    substeps: int = 10
    seed: int = 0
    noise_variant: str = "A"
    noise_sigma: float = 0.0
    velocity: str = "difference"
    disturbance_amplitude: Any = 1.0
    disturbance_frequency: Any = 0.5
    disturbance_phase: Any = 0.0
    measurement_delay: int | None = None
    actuation_delay: int | None = None

    @classmethod
    def _make(cls, owner: str, values: Mapping, **context) -> PaperSettings:
        out = cls(**values)
        v.check_number(owner, "noise_sigma", out.noise_sigma, lo=0.0)
        v.check_choice(owner, "noise_variant", out.noise_variant, ("A", "B"))
        return out


@dataclass(frozen=True)
class ScenarioSettings(_Settings):
    """The settings of a robot scenario (:mod:`tdcontrol.cases.scenarios`) after the
    overrides, validated: the run, the plant, the nominal model and the gain rule. Per-joint
    values are tuples (lists in the mapping view and :meth:`as_dict`).

    Attributes:
        scenario: the scenario's name (context: not a setting, kept by :meth:`replace`).
        duration: length of the run [s], at most the scenario's (10 s).
        dt: sample period [s] (1 ms). substeps: engine steps per sample (10).
        seed: seed of the measurement noise. velocity: ``"difference"`` or ``"measured"``.
        noise_sigma: position noise [rad], scalar or per joint (0: none).
        noise_variant: ``"A"`` or ``"B"`` (as for the paper's cases).
        disturbance_amplitude: ``A`` per joint [N m] (default 1 % of each torque limit).
        disturbance_frequency: per joint [Hz]. disturbance_phase: per joint [rad].
        payload_mass: mass attached at the flange [kg] (0: none). payload_time: when [s].
        payload_offset: its position in the flange frame [m], 3 values.
        Fv: viscous friction per joint [N m s/rad]. Fc: Coulomb friction per joint [N m].
        mass_scale: the nominal model's masses relative to the arm's.
        friction_scale: the nominal model's friction relative to the arm's, scalar or per
            joint.
        error_scale: ``eps`` of the gain rule. time_scale: ``T_s`` of the gain rule.
        bounds_margin: margin around the via points where ``M_bar`` is chosen [rad].
        measurement_delay, actuation_delay: loop delays [samples], or None (none).
    """

    _CONTEXT: ClassVar[tuple[str, ...]] = ("scenario",)
    _LISTS: ClassVar[tuple[str, ...]] = (
        "noise_sigma", "disturbance_amplitude", "disturbance_frequency", "disturbance_phase",
        "payload_offset", "Fv", "Fc", "friction_scale")

    scenario: str
    duration: float
    dt: float
    substeps: int
    seed: int
    velocity: str
    noise_sigma: float | tuple[float, ...]
    noise_variant: str
    disturbance_amplitude: tuple[float, ...]
    disturbance_frequency: tuple[float, ...]
    disturbance_phase: tuple[float, ...]
    payload_mass: float
    payload_time: float
    payload_offset: tuple[float, float, float]
    Fv: tuple[float, ...]
    Fc: tuple[float, ...]
    mass_scale: float
    friction_scale: float | tuple[float, ...]
    error_scale: float
    time_scale: float
    bounds_margin: float
    measurement_delay: int | None = field(default=None)
    actuation_delay: int | None = field(default=None)

    @classmethod
    def from_values(cls, scenario: str, values: Mapping) -> ScenarioSettings:
        """Settings from values already checked (:func:`tdcontrol.cases.scenarios.
        scenario_settings` makes them)."""
        return cls(scenario=scenario, **{k: _tuple(val) for k, val in values.items()})

    #: ``check(owner, scenario, values) -> dict``: the scenario family's validation, set by
    #: :mod:`tdcontrol.cases.scenarios` when it is imported (it defines the scenarios; this
    #: module sits below it).
    _check: ClassVar[Any] = None

    @classmethod
    def _make(cls, owner: str, values: Mapping, *, scenario: str) -> ScenarioSettings:
        return cls.from_values(scenario, cls._check(owner, scenario, values))

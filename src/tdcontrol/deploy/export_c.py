"""Export a TDC-family controller as portable C99 that computes what ``Controller.step`` does.

The generated ``tdc_NAME.c`` follows :func:`tdcontrol.controllers.kernels.controller_step`
operation by operation and in the same order: the start-up of docs/reproduction.md item 5, the
velocity from backward differences when no velocity is measured, the delayed acceleration with
its optional low-pass filter and history of ``L`` samples, the TDE of eq. (4), the bracket of
the law (eq. (6) TDC, eq. (38) NTSM, eq. (37) CNTSM, eq. (39) or eq. (11) ANTSM), the adaptive
law of eq. (10) with its clamp, the torque limit fed back to the TDE, and the bad-measurement
policy. Compiled without contraction of multiply-adds (``-ffp-contract=off``, the default of
``-std=c99`` with GCC), the torques agree with ``Controller.step`` to the last bit; the tests
replay simulator logs through the generated ``replay`` program to check it.

Choices of the generated code:

* The law, the number of joints ``N``, the delay ``L`` [samples], the switching form, the
  bad-measurement policy, whether ``M_bar`` is diagonal and whether torques are limited are fixed
  at export time: only the code of that controller is generated.
* The gains are the exported values, written as exact hexadecimal floating-point constants in
  one ``static const`` table of ``tdc_NAME.c``; ``init`` copies them into the caller's state
  struct, so that a user may retune ``st.p`` at run time and so that the compiler evaluates
  every power at run time with the same ``pow`` as the simulator (a power folded at compile time
  may round differently in the last bit).
* No dynamic allocation, no mutable global state, no header beyond ``<math.h>``.
* Every fault path is ``step_packed``'s: the reference and the measurement are checked, the
  step is computed into local variables and committed only when its result is finite, so a
  refused sample changes nothing and no torque is written but on ``OK`` and ``HELD``; ``hold``
  is bounded (``max_held``, then ``HOLD_EXPIRED``); a torque limit is required unless
  ``unlimited``; the source refuses ``-ffast-math`` builds with ``#error``.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _atomic
from .. import _validate as v
from ..controllers import Controller, registry
from ..controllers import kernels as K
from ..controllers.laws import (
    ANTSM_SIGN_TITLE,
    LAW_ANTSM,
    LAW_CNTSM,
    LAW_NTSM,
    LAW_PID,
    LAW_TDC,
    LAW_TDE_STA,
    LAWS,
)
from ..errors import ParameterError, ParameterTypeError

__all__ = ["export_c", "CExport", "EXPORTABLE", "replay_input", "DEFAULT_MAX_HELD"]

_OWN = "export_c"

#: Default of ``max_held``: consecutive samples the ``hold`` policy repeats the last torque
#: before ``step`` returns ``TDC_NAME_HOLD_EXPIRED`` (10 ms at 1 kHz).
DEFAULT_MAX_HELD = 10
#: Largest ``max_held`` accepted (it is stored in an ``unsigned int``, 16 bits at least).
MAX_MAX_HELD = 32767


#: The laws of :data:`~tdcontrol.controllers.laws.LAWS` this generator writes, by their codes:
#: the one table of what the C export knows. A law not in it (the model-based baseline, or a
#: law added to ``LAWS`` later) is refused with a :class:`ParameterError`, by name and as an
#: object, through :data:`EXPORTABLE`.
_C_LAWS = frozenset({LAW_TDC, LAW_NTSM, LAW_CNTSM, LAW_ANTSM, LAW_TDE_STA, LAW_PID})

#: The C field, gain row ``G_*`` and comment of each gain a law of :data:`_C_LAWS` reads, by
#: its paper name (``LawSpec.gains`` gives the law's gains and their order).
_GAIN_FIELDS = {
    "kp": (K.G_KP, "[1/s^2]"), "kd": (K.G_KD, "[1/s]"),  # eq. (6)
    "k": (K.G_K, "surface gain, eq. (7)"), "a": (K.G_A, "surface exponent"),
    "phi": (K.G_PHI, "boundary layer [rad]"),
    "rho1": (K.G_RHO1, "linear reaching gain [1/s^2]"), "beta": (K.G_BETA, "reaching exponent"),
    "rho2": (K.G_RHO2, "reaching gain"),
    "eta": (K.G_ETA, "adaptation rate, eq. (10) (0: fixed gain)"),
    "Delta": (K.G_DELTA, "dead zone on |s|, eq. (10)"),
    "K_min": (K.G_KMIN, "lower bound of K_hat"), "K_max": (K.G_KMAX, "upper bound of K_hat"),
    "K0": (K.G_K0, "initial K_hat"),
    # tde-sta (Kali et al. 2018, docs/baselines.md)
    "lam": (K.G_LAM, "surface slope [1/s]"), "k1": (K.G_K1, "square-root gain"),
    "k2": (K.G_K2, "super-twisting integral gain [rad/s^3]"),
    # pid (docs/baselines.md): torque gains
    "Kp": (K.G_KP, "[N m/rad]"), "Ki": (K.G_KI, "[N m/(rad s)]"), "Kd": (K.G_KD, "[N m s/rad]"),
}


def _writes(law: int) -> bool:
    """Whether the generator writes law ``law``: one of :data:`_C_LAWS`, not model-based."""
    return law in _C_LAWS and not LAWS[law].model_based


#: The registered controllers :func:`export_c` can write (those whose law the generator
#: knows), by their command-line names.
EXPORTABLE = {name: cls for name, cls in registry.CONTROLLERS.items()
              if not cls.model_based and _writes(cls.law)}


@dataclass(frozen=True)
class CExport:
    """What :func:`export_c` wrote.

    Attributes:
        header, source, replay, readme: the paths of ``tdc_NAME.h``, ``tdc_NAME.c``,
            ``replay.c`` and ``README.md``.
        prefix: the C identifier prefix (``"tdc_antsm"``).
        lines, bytes: size of the controller's code (``.h`` plus ``.c``).
        flops: floating-point operations of the worst-case step (additions, subtractions,
            multiplications, divisions; ``pow`` calls counted in ``pow_calls``).
        pow_calls: calls of ``pow`` per step.
        state_doubles: doubles in the state struct (gains included).
        max_held: consecutive samples the ``hold`` policy may hold (``TDC_NAME_MAX_HELD``).
    """

    header: Path
    source: Path
    replay: Path
    readme: Path
    prefix: str
    lines: int
    bytes: int
    flops: int
    pow_calls: int
    state_doubles: int
    max_held: int = DEFAULT_MAX_HELD


def _make_controller(controller, n, dt, params) -> Controller:
    if isinstance(controller, Controller):
        for name, value in (("n", n), ("dt", dt), ("params", params)):
            if value is not None:
                raise ParameterError(
                    f"{_OWN}.{name} applies only to a controller given by name; got a "
                    f"{type(controller).__name__} object and {name} = {v.fmt(value)}",
                    owner=_OWN, name=name, value=value)
        if type(controller) not in EXPORTABLE.values():
            raise ParameterError(
                f"{_OWN}.controller must be a controller of the TDC family, tde-sta or pid "
                f"({', '.join(EXPORTABLE)}), got {type(controller).__name__}",
                owner=_OWN, name="controller", value=controller)
        return controller
    if not isinstance(controller, str):
        raise ParameterTypeError(
            f"{_OWN}.controller must be a Controller or a name ({', '.join(EXPORTABLE)}), "
            f"got {type(controller).__name__}", owner=_OWN, name="controller", value=controller)
    name = v.check_choice(_OWN, "controller", controller, EXPORTABLE)
    params = dict(params or {})
    v.check_no_unknown(f"{_OWN}.params", params,
                       (*registry.parameters(name), "dt", "on_bad_measurement",
                        *registry.estimator_options(name)))
    if dt is not None:
        params["dt"] = dt
        if "L" in registry.parameters(name):  # PID has no TDE delay
            params.setdefault("L", dt)
    return registry.build(name, n, **params)


def _check_estimator(ctrl: Controller) -> None:
    """The generated code differentiates by backward differences and computes the plain TDE of
    eq. (4): a controller with another velocity estimator or the filtered TDE is refused."""
    velocity = getattr(ctrl, "velocity", "difference")
    if velocity != "difference":
        raise ParameterError(
            f"{_OWN}: velocity={velocity!r} is not available in the C export, which writes "
            "backward differences only (velocity='difference'); export the controller built "
            "without velocity=", owner=_OWN, name="velocity", value=velocity)
    if getattr(ctrl, "filtered_tde", False):
        raise ParameterError(
            f"{_OWN}: filtered_tde=True is not available in the C export, which writes the "
            "plain TDE of eq. (4)", owner=_OWN, name="filtered_tde", value=True)


def _check_out_dir(out_dir) -> Path:
    """``out_dir`` as a Path: a str or path-like naming a folder (existing or not)."""
    if isinstance(out_dir, bytes) or not isinstance(out_dir, str | os.PathLike):
        raise ParameterTypeError(
            f"{_OWN}.out_dir must be a folder name (str or path), got {v.fmt(out_dir)}",
            owner=_OWN, name="out_dir", value=out_dir)
    out = Path(out_dir)
    if str(out_dir) == "":
        v.reject(_OWN, "out_dir", "name a folder", out_dir)
    if out.exists() and not out.is_dir():
        v.reject(_OWN, "out_dir", "be a folder (it names an existing file)", str(out_dir))
    return out


def _check_limit(ctrl: Controller, unlimited: bool) -> None:
    """A motor controller needs a torque limit: finite ``tau_max`` on every joint, unless
    ``unlimited`` (then the controller must have none)."""
    if ctrl.tau_max is None:
        if not unlimited:
            raise ParameterError(
                f"{_OWN}: the controller has no torque limit; give tau_max (N m, one per "
                "joint or one for all) for the motors, or pass unlimited=True (command line: "
                "--unlimited) to export a controller without one",
                owner=_OWN, name="tau_max", value=None)
        return
    if unlimited:
        raise ParameterError(
            f"{_OWN}: unlimited=True, but the controller has tau_max = "
            f"{v.fmt(ctrl.tau_max.tolist())}; drop one of them",
            owner=_OWN, name="unlimited", value=True)
    if not np.all(np.isfinite(ctrl.tau_max)):
        v.reject(_OWN, "tau_max", "be finite on every joint for the C export",
                 ctrl.tau_max.tolist())


def export_c(controller, out_dir, *, n: int | None = None, dt: float | None = None,
             params: dict | None = None, unlimited: bool = False,
             max_held: int = DEFAULT_MAX_HELD) -> CExport:
    """Write ``tdc_NAME.h``, ``tdc_NAME.c``, ``replay.c`` and ``README.md`` into ``out_dir``.

    Everything is validated and the four texts are generated before anything is written; the
    files are then written together (each atomically): all four, or none on an error.

    Args:
        controller: a :class:`~tdcontrol.controllers.TDC`, ``NTSM``, ``CNTSM`` or ``ANTSM``
            object, or one of the names ``"tdc"``, ``"ntsm"``, ``"cntsm"``, ``"antsm"``.
        out_dir: the folder to write (created if missing; files of the same name replaced).
        n: number of joints of a controller given by name (default 2).
        dt: sample period [s] of a controller given by name (default the class's, 1 ms); the TDE
            delay ``L`` defaults to one sample of it.
        params: the gains of a controller given by name, as the class's keyword arguments.
        unlimited: export a controller without a torque limit. By default the controller must
            have a finite ``tau_max`` [N m]: the generated code is for motors.
        max_held: with ``on_bad_measurement="hold"``, how many consecutive samples ``step``
            may repeat the last torque; the next bad one returns ``TDC_NAME_HOLD_EXPIRED``
            (and every later step, until ``reset``).

    Returns:
        A :class:`CExport` with the paths written and the code's size and cost.

    Raises:
        ParameterError: an unknown name or gain, a controller outside the TDC family, no
            torque limit without ``unlimited``, or a sample period whose rate overflows.
        ParameterTypeError: an argument of the wrong type (``out_dir``, ``params``...).
    """
    out, gen, texts = _generate(controller, out_dir, n, dt, params, unlimited, max_held)
    return _c_export(gen, _write_texts(out, texts), texts)


def _generate(controller, out_dir, n, dt, params, unlimited, max_held) -> tuple:
    """Validate :func:`export_c`'s arguments and generate its four texts, writing nothing:
    ``(out_dir as a Path, the generator, {file name: text})`` (the mujoco plugin adds to it)."""
    out = _check_out_dir(out_dir)
    if params is not None and not isinstance(params, Mapping):
        raise ParameterTypeError(
            f"{_OWN}.params must be a mapping of parameter names to values or None, got "
            f"{v.fmt(params)}", owner=_OWN, name="params", value=params)
    unlimited = v.check_bool(_OWN, "unlimited", unlimited)
    max_held = v.check_int(_OWN, "max_held", max_held, lo=1, hi=MAX_MAX_HELD)
    ctrl = _make_controller(controller, n, dt, params)
    _check_estimator(ctrl)
    _check_limit(ctrl, unlimited)
    if not np.isfinite(1.0 / ctrl.dt):
        v.reject(_OWN, "dt", "be a sample period whose rate 1/dt is finite", ctrl.dt)
    gen = _Generator(ctrl, max_held)
    texts = {f"{gen.prefix}.h": gen.header(), f"{gen.prefix}.c": gen.source(),
             "replay.c": gen.replay(), "README.md": gen.readme()}
    return out, gen, texts


def _write_texts(out: Path, texts: dict) -> list:
    """Write ``texts`` into ``out`` together, each atomically: all of them or none."""
    paths = [out / name for name in texts]
    with contextlib.ExitStack() as stack:
        for path, text in zip(paths, texts.values(), strict=True):
            tmp = stack.enter_context(_atomic.atomic_path(path))
            with open(tmp, "x", encoding="utf-8", newline="") as fh:
                fh.write(text)
    return paths


def _c_export(gen, paths: list, texts: dict) -> CExport:
    """The :class:`CExport` of the first four ``paths`` written from ``texts``."""
    header, source, replay, readme = paths[:4]
    code = texts[header.name] + texts[source.name]
    return CExport(header=header, source=source, replay=replay, readme=readme,
                   prefix=gen.prefix, lines=code.count("\n"), bytes=len(code.encode()),
                   flops=gen.flops, pow_calls=gen.pow_calls, state_doubles=gen.state_doubles,
                   max_held=gen.max_held)


def _c_double(x: float, name: str = "params") -> str:
    """An exact C99 literal of ``x`` (hexadecimal), with its decimal value as a comment."""
    x = float(x)
    if not np.isfinite(x):  # a gain derived from an extreme dt may overflow
        raise ParameterError(f"{_OWN}: {name} is {x!r}, which C cannot hold as a gain; "
                             "nothing was written", owner=_OWN, name=name, value=x)
    return f"{x.hex()} /* {x!r} */"


class _Generator:
    """The C text of one controller (see the module docstring)."""

    def __init__(self, ctrl: Controller, max_held: int = DEFAULT_MAX_HELD):
        self.ctrl = ctrl
        self.max_held = max_held
        self.n = ctrl.n
        self.L = ctrl.delay_samples
        self.law = int(ctrl.icfg[0])
        self.sign = self.law == LAW_ANTSM and int(ctrl.icfg[1]) == K.SWITCH_SIGN
        self.sta = self.law == LAW_TDE_STA  # a linear surface and a super-twisting integral
        self.pid = self.law == LAW_PID  # its own torque and an integral of the error, no TDE
        # The state array of a law's own (tde-sta's w, PID's integral of e): field, comment.
        self.own_state = (("w_sta", "super-twisting integral of the next sample [rad/s^2]")
                          if self.sta else ("z_pid", "integral of the error [rad s]")
                          if self.pid else None)
        self.hold = int(ctrl.icfg[3]) == K.BAD_HOLD
        m = np.asarray(ctrl.M_bar)
        self.diagonal = bool(np.array_equal(m, np.diag(np.diag(m))))
        self.limited = ctrl.tau_max is not None
        # Continuous joints: errors and differences wrapped to (-pi, pi] (gain row G_WRAP).
        self.wrapped = bool(np.any(np.asarray(ctrl.gains[K.G_WRAP]) != 0.0))
        self.prefix = "tdc_" + ctrl.name.replace("-", "_")  # a C identifier (tde-sta)
        self.P = self.prefix.upper()
        self.version = importlib.metadata.version("tdcontrol")
        self.flops, self.pow_calls = self._operation_count()
        self.state_doubles = self._state_doubles()
        # Two 64-bit counters, an unsigned int and three ints after the doubles (LP64).
        self.state_bytes = 8 * self.state_doubles + 8 + 8 + 4 + 3 * 4
        # v, w, filt, ddq_L, h, s, u (and K_new for the adaptive law, w_sta_new for tde-sta)
        # in step().
        self.stack_doubles = (8 if LAWS[self.law].adaptive or self.own_state else 7) * self.n

    # -- what the law needs -------------------------------------------------------------------
    def gain_rows(self) -> list:
        """``(field, G_* row, unit)`` of the per-joint gains this law reads, in the order of
        its ``LawSpec.gains``, then the torque limit and the continuous joints when exported."""
        rows = [(name, *_GAIN_FIELDS[name]) for name in LAWS[self.law].gains]
        if self.limited:
            rows.append(("tau_max", K.G_TAU_MAX, "torque limit [N m]"))
        if self.wrapped:
            rows.append(("wrap", K.G_WRAP, "1: a continuous joint, differences wrapped"))
        return rows

    def _operation_count(self) -> tuple:
        """Floating-point operations and ``pow`` calls of one full step (the held step of
        ``hold`` does none), counted from the code below."""
        n = self.n
        per_joint = 2 + 5 + 2  # velocity, filtered acceleration, errors e and de
        pows = 0
        if self.law == LAW_TDC:
            per_joint += 4
        elif self.sta:
            per_joint += 2 + 6 + 3  # s = de + lam e; v; w + dt k2 sgn(s) (and a sqrt)
        elif self.pid:
            per_joint += 2 + 5  # z + dt e; Kp e + Ki z + Kd de
        else:
            per_joint += 4 + 4  # s = e + k sig(de, a); N = sig(de, 2 - a) / (a k)
            pows += 2
            if self.law == LAW_NTSM:
                per_joint += 4
            elif self.sign:
                per_joint += 8
                pows += 1
            else:
                per_joint += 6 + (3 if self.law == LAW_ANTSM else 0)
                pows += 2
            if self.law == LAW_ANTSM:
                per_joint += 4  # eq. (10)
        if self.wrapped:
            per_joint += 2 * 4  # two wrapped differences: a - b, pi - x, a division, x + 2 pi f
        # TDE h = tau(k-L) - M_bar ddq(k-L) and torque M_bar v + h.
        matrix = 3 if self.diagonal else 2 * n + 1
        per_joint += 2 * matrix
        return per_joint * n, pows * n

    def _state_doubles(self) -> int:
        n = self.n
        gains = 2 + n * len(self.gain_rows()) + (n if self.diagonal else n * n)
        # q_prev, dq_prev, ddq_filt, K_next, tau, s, h_hat, K_hat; ddq and tau histories;
        # tde-sta's super-twisting integral.
        return gains + 8 * n + 2 * self.L * n + (n if self.own_state else 0)

    # -- the header ---------------------------------------------------------------------------
    def title(self) -> str:
        """The law's one-line title (``LawSpec.title``; ANTSM with ``sgn`` switching has its
        own)."""
        return ANTSM_SIGN_TITLE if self.sign else LAWS[self.law].title

    def header(self) -> str:
        P, p, n = self.P, self.prefix, self.n
        fields = "\n".join(f"    double {name}[{P}_N]; /* {unit} */"
                           for name, _row, unit in self.gain_rows())
        m_bar = (f"    double M_bar[{P}_N]; /* diagonal of the constant inertia estimate "
                 f"[kg m^2] */" if self.diagonal else
                 f"    double M_bar[{P}_N][{P}_N]; /* constant inertia estimate [kg m^2] */")
        sta = (f"\n    double {self.own_state[0]}[{P}_N]; /* {self.own_state[1]} */"
               if self.own_state else "")
        return f"""\
/* {p}.h: {self.title()},
 * {n} joint(s), exported by tdcontrol {self.version}. See README.md beside this file.
 *
 * Call {p}_init() once, then {p}_step() every sample period; the first step with a finite
 * position (or {p}_reset()) performs the start-up of the simulator: q(-1) = q(0),
 * tau(-1) = 0, K_hat(0) = K0. Act on every return code but {P}_OK and {P}_HELD. */
#ifndef {P}_H
#define {P}_H

#ifdef __cplusplus
extern "C" {{
#endif

#define {P}_N {n} /* joints */
#define {P}_L {self.L} /* TDE delay L [samples] */
#define {P}_DT {float(self.ctrl.dt)!r} /* sample period [s] the gains were exported for */
#define {P}_MAX_HELD {self.max_held} /* on_bad_measurement = "hold": consecutive samples held */
#define {P}_POLICY_HOLD {int(self.hold)} /* 1: "hold", 0: "raise" (exported policy) */

/* Return codes of {p}_step() (and {p}_reset()). On every code but OK and HELD no torque is
 * written and the state is unchanged (as Controller.step, which raises instead). */
#define {P}_OK 0
#define {P}_BAD_MEASUREMENT 1 /* a non-finite q or dq ("raise"; or before the first good sample) */
#define {P}_HELD 2 /* "hold": a refused sample; the last torque written again */
#define {P}_BAD_ARGUMENT 3 /* a NULL pointer where an array is required */
#define {P}_BAD_REFERENCE 4 /* a non-finite q_d, dq_d or ddq_d ("raise") */
#define {P}_NOT_FINITE 5 /* finite inputs, non-finite torque or estimates: undone ("raise") */
#define {P}_HOLD_EXPIRED 6 /* "hold": more than {P}_MAX_HELD consecutive samples refused; returned
                               until {p}_reset() or {p}_init(): stop the motors */

/* The gains (filled by {p}_init() with the exported values). */
typedef struct {{
    double dt; /* sample period [s] */
    double alpha; /* low-pass coefficient of the acceleration estimate (1: no filter) */
{fields}
{m_bar}
}} {p}_params;

/* Everything the controller remembers; the caller owns it (no allocation, no globals). */
typedef struct {{
    {p}_params p;
    double q_prev[{P}_N]; /* last good position [rad] */
    double dq_prev[{P}_N]; /* velocity estimate of the previous sample [rad/s] */
    double ddq_filt[{P}_N]; /* low-pass state of the acceleration [rad/s^2] */
    double K_next[{P}_N]; /* adaptive gain of the next sample, eq. (10) */
    double ddq_hist[{P}_L][{P}_N]; /* ddq(k-1) ... ddq(k-L) [rad/s^2] */
    double tau_hist[{P}_L][{P}_N]; /* tau(k-1) ... tau(k-L) [N m] */
    double tau[{P}_N]; /* torque of the last sample [N m] */
    double s[{P}_N]; /* sliding variable of the last sample, eq. (7) (NaN: none) */
    double h_hat[{P}_N]; /* TDE of the last sample, eq. (4) [N m] */
    double K_hat[{P}_N]; /* adaptive gain used at the last sample (NaN: not adaptive) */{sta}
    unsigned long long samples; /* good samples since the start-up (64 bits: never wraps) */
    unsigned long long held; /* samples held since the start-up */
    unsigned int held_run; /* consecutive samples held, at most {P}_MAX_HELD */
    int started; /* the start-up has run */
    int first; /* the next good sample is the first after the start-up */
    int expired; /* {P}_HOLD_EXPIRED was returned: every step refused until reset */
}} {p}_state;

/* Load the exported gains; the next {p}_step() with a finite q performs the start-up. */
void {p}_init({p}_state *st);

/* Start-up at the position q0 [rad] (Controller.reset(q0)); keeps st->p. Returns {P}_OK, or
 * {P}_BAD_MEASUREMENT for a non-finite q0 and {P}_BAD_ARGUMENT for NULL (nothing changed). */
int {p}_reset({p}_state *st, const double q0[{P}_N]);

/* One control sample: the measured position q [rad], the measured velocity dq [rad/s] or
 * NULL (backward differences of q), the reference q_d [rad], dq_d [rad/s], ddq_d [rad/s^2];
 * writes the torque tau [N m] on {P}_OK and {P}_HELD only. Returns one of the codes above. */
int {p}_step({p}_state *st, const double q[{P}_N], const double *dq,
{" " * (len(p) + 10)}const double q_d[{P}_N], const double dq_d[{P}_N],
{" " * (len(p) + 10)}const double ddq_d[{P}_N], double tau[{P}_N]);

#ifdef __cplusplus
}}
#endif

#endif /* {P}_H */
"""

    # -- the source ---------------------------------------------------------------------------
    def _gain_table(self) -> str:
        ctrl, n = self.ctrl, self.n
        lines = [f"    {_c_double(ctrl.fcfg[0], 'dt')}, /* dt */",
                 f"    {_c_double(ctrl.fcfg[1], 'alpha')}, /* alpha */"]
        for name, row, _unit in self.gain_rows():
            vals = ", ".join(_c_double(x, name) for x in ctrl.gains[row])
            lines.append(f"    {{{vals}}}, /* {name} */")
        m = np.asarray(ctrl.M_bar)
        if self.diagonal:
            diag = ", ".join(_c_double(x, "M_bar") for x in np.diag(m))
            lines.append(f"    {{{diag}}}, /* M_bar */")
        else:
            rows = ",\n     ".join("{" + ", ".join(_c_double(x, "M_bar") for x in m[i]) + "}"
                                   for i in range(n))
            lines.append(f"    {{{rows}}}, /* M_bar */")
        return "\n".join(lines)

    def _law(self) -> str:
        """The bracket ``v`` of the law for joint ``i`` and the adaptive update (into
        ``K_new``, committed with the rest of the step)."""
        if self.law == LAW_TDC:
            return """\
        /* eq. (6): linear error dynamics */
        v[i] = ddq_d[i] + p->kp[i] * e + p->kd[i] * de;
        s[i] = NAN;"""
        if self.pid:
            return """\
        /* PID on the joint error (no TDE), torque gains: tau = Kp e + Ki z + Kd de with z the
         * integral of e, this sample's error included (forward Euler). */
        z_pid_new[i] = st->z_pid[i] + p->dt * e;
        v[i] = p->Kp[i] * e + p->Ki[i] * z_pid_new[i] + p->Kd[i] * de;
        s[i] = NAN;"""
        if self.sta:
            return """\
        /* TDE with a super-twisting reaching law (Kali et al. 2018): the linear surface
         * s = de + lam e, v = ddq_d + lam de + k1 sig(s)^(1/2) + w, and the integral
         * w + dt k2 sgn(s) of the next sample (committed with the rest of the step). */
        s[i] = de + p->lam[i] * e;
        v[i] = ddq_d[i] + p->lam[i] * de + p->k1[i] * (sqrt(fabs(s[i])) * sgn(s[i]))
               + st->w_sta[i];
        w_sta_new[i] = st->w_sta[i] + p->dt * (p->k2[i] * sgn(s[i]));"""
        text = """\
        s[i] = e + p->k[i] * sig(de, p->a[i]); /* eq. (7) */
        /* NTSM error dynamics term of eqs. (11), (37)-(39) */
        Nt = sig(de, 2.0 - p->a[i]) / (p->a[i] * p->k[i]);
"""
        if self.law == LAW_NTSM:
            return text + """\
        /* eq. (38) */
        v[i] = ddq_d[i] + Nt + p->rho2[i] * sat(s[i] / p->phi[i]);"""
        if self.sign:
            text += """\
        /* eq. (11) */
        v[i] = ddq_d[i] + Nt + p->rho1[i] * s[i] + p->rho2[i] * sig(s[i], p->beta[i])
               + K * sgn(s[i]);"""
        else:
            text += f"""\
        /* eq. ({"39" if self.law == LAW_ANTSM else "37"}) */
        v[i] = ddq_d[i] + Nt + p->rho1[i] * s[i]
               + p->rho2[i] * sat(sig(s[i], p->beta[i]) / pow(p->phi[i], p->beta[i]));"""
            if self.law == LAW_ANTSM:
                text += """
        v[i] += K * sat(s[i] / p->phi[i]);"""
        if self.law == LAW_ANTSM:
            text += """
        /* eq. (10): forward Euler, clamped to [K_min, K_max]; used from the next sample on.
         * The clamp selects as Python's max() and min() do. */
        K = K + p->dt * p->eta[i] * sgn(fabs(s[i]) - p->Delta[i]);
        K = (p->K_min[i] > K) ? p->K_min[i] : K;
        K_new[i] = (p->K_max[i] < K) ? p->K_max[i] : K;"""
        return text

    def source(self) -> str:
        """The text of ``tdc_NAME.c``: the head with the gain table, the helpers the law needs,
        ``init`` and ``reset``, and the step function (see :meth:`_step`)."""
        return self._source_head() + self._helpers() + self._init_and_reset() + self._step()

    def _source_head(self) -> str:
        """The file comment, the build guards, the includes, the size macros and the
        ``static const`` table of the exported gains."""
        P, p = self.P, self.prefix
        return f"""\
/* {p}.c: {self.title()},
 * exported by tdcontrol {self.version} from
 * {self.ctrl!r}
 *
 * This file follows tdcontrol.controllers.kernels.controller_step operation by operation.
 * Build it without contraction of multiply-adds (-ffp-contract=off, the default of -std=c99
 * with GCC) for torques identical to the simulator's; see README.md for the flags. */

/* The finiteness checks are what keep a bad sample from reaching the motors: a build that
 * assumes every number finite would remove them. */
#if defined(__FAST_MATH__) || (defined(__FINITE_MATH_ONLY__) && __FINITE_MATH_ONLY__) \\
    || defined(_M_FP_FAST)
#error "{p}.c must not be built with -ffast-math, -Ofast or -ffinite-math-only (README.md)"
#endif
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF /* no fused multiply-adds: the simulator's roundings */
#endif

#include <math.h>

#include "{p}.h"

#define N {P}_N
#define L {P}_L

/* The exported gains: exact hexadecimal constants (decimal values in the comments). */
static const {p}_params GAINS = {{
{self._gain_table()}
}};
"""

    def _helpers(self) -> str:
        """The static functions the law reads: ``sgn`` and ``sig`` of eqs. (7)-(8) for a
        sliding law, ``sat`` for a boundary layer, the wrapped difference of a continuous
        joint [rad]; only those of this controller."""
        helpers = ""
        if self.sta:
            helpers = """
/* Sign function: sgn(0) = 0. */
static double sgn(double x)
{
    if (x > 0.0) return 1.0;
    if (x < 0.0) return -1.0;
    return 0.0;
}
"""
        if LAWS[self.law].sliding:
            helpers = """
/* Sign function of eq. (8): sgn(0) = 0. */
static double sgn(double x)
{
    if (x > 0.0) return 1.0;
    if (x < 0.0) return -1.0;
    return 0.0;
}

/* sig(x)^p = |x|^p sgn(x), element of eq. (7). */
static double sig(double x, double p)
{
    if (x == 0.0) return 0.0;
    return pow(fabs(x), p) * sgn(x);
}
"""
            if not self.sign:
                helpers += """
/* x clipped to [-1, 1]. */
static double sat(double x)
{
    if (x > 1.0) return 1.0;
    if (x < -1.0) return -1.0;
    return x;
}
"""
        if self.wrapped:
            helpers += f"""
#define PI_ {np.pi.hex()} /* {np.pi!r} */

/* x [rad] wrapped to (-pi, pi]: the shortest signed angle of a continuous joint. */
static double wrap_angle(double x)
{{
    return x + 2.0 * PI_ * floor((PI_ - x) / (2.0 * PI_));
}}

/* a - b, wrapped when the joint is continuous (the plain difference otherwise). */
static double difference(double a, double b, double wrap)
{{
    if (wrap != 0.0) return wrap_angle(a - b);
    return a - b;
}}
"""
        return helpers

    def _init_and_reset(self) -> str:
        """``all_finite``, ``init`` (the gains into the state) and ``reset``: the start-up of
        docs/reproduction.md item 5, ``q(-1) = q(0)``, ``tau(-1) = 0``, ``K_hat(0) = K0``;
        and, for ``hold``, the bounded hold."""
        P, p = self.P, self.prefix
        k_reset = ("st->K_next[i] = st->p.K0[i];" if LAWS[self.law].adaptive else
                   "st->K_next[i] = 0.0; /* no adaptive gain (K0 = 0) */")
        sta_reset = (f"\n        st->{self.own_state[0]}[i] = 0.0;" if self.own_state
                     else "")
        hold = f"""
/* on_bad_measurement = "hold": repeat the last torque for at most {P}_MAX_HELD consecutive
 * samples, state untouched (st->s and st->h_hat stay the last sample's, st->K_hat shows the
 * gain of the next); then {P}_HOLD_EXPIRED, until reset, with no torque written. */
static int hold({p}_state *st, double tau[N])
{{
    int i;
    if (st->held_run >= {P}_MAX_HELD) {{
        st->expired = 1;
        return {P}_HOLD_EXPIRED;
    }}
    for (i = 0; i < N; ++i) {{
        tau[i] = st->tau[i];
        st->K_hat[i] = st->K_next[i];
    }}
    st->held += 1;
    st->held_run += 1;
    return {P}_HELD;
}}
""" if self.hold else ""
        return f"""
static int all_finite(const double *x)
{{
    int i;
    for (i = 0; i < N; ++i)
        if (!isfinite(x[i])) return 0;
    return 1;
}}
{hold}
void {p}_init({p}_state *st)
{{
    if (st == 0) return;
    st->p = GAINS;
    st->started = 0;
    st->expired = 0;
}}

int {p}_reset({p}_state *st, const double q0[N])
{{
    int i, r;
    if (st == 0 || q0 == 0) return {P}_BAD_ARGUMENT;
    if (!all_finite(q0)) return {P}_BAD_MEASUREMENT;
    for (i = 0; i < N; ++i) {{
        st->q_prev[i] = q0[i];
        st->dq_prev[i] = 0.0;
        st->ddq_filt[i] = 0.0;
        {k_reset}
        st->tau[i] = 0.0;
        st->s[i] = 0.0;
        st->h_hat[i] = 0.0;
        st->K_hat[i] = NAN;{sta_reset}
        for (r = 0; r < L; ++r) {{
            st->ddq_hist[r][i] = 0.0;
            st->tau_hist[r][i] = 0.0;
        }}
    }}
    st->samples = 0;
    st->held = 0;
    st->held_run = 0;
    st->started = 1;
    st->first = 1;
    st->expired = 0;
    return {P}_OK;
}}
"""

    # -- the step function --------------------------------------------------------------------
    def _step(self) -> str:
        """``step``, in the order of ``controller_step`` and ``step_packed``: the arguments,
        the start-up, the reference and the measurement, the velocity and the delayed
        acceleration, the TDE of eq. (4), the law, the torque [N m], the check of the result,
        and only then the commit into the state (a refused step changes nothing)."""
        return (self._step_entry() + self._step_estimates() + self._step_law()
                + self._step_torque() + self._step_check() + self._step_commit())

    def _step_declarations(self) -> str:
        """The local variables of ``step``: only those this controller uses."""
        decl = ["const " + self.prefix + "_params *p;",
                "double v[N]; /* bracket of the law [rad/s^2] */",
                "double w[N]; /* velocity estimate [rad/s] */",
                "double filt[N]; /* acceleration estimate ddq(k-1) [rad/s^2] */",
                "double ddq_L[N]; /* ddq(k-L) [rad/s^2] */",
                "double h[N]; /* TDE [N m] */",
                "double s[N];",
                "double u[N]; /* torque [N m] */",
                "double e, de, dq_old, ddq_raw;"]
        if not self.diagonal:
            decl.append("double acc;")
        if LAWS[self.law].sliding:
            decl.append("double Nt;")
        if LAWS[self.law].adaptive:
            decl.append("double K, K_new[N];")
        if self.own_state:
            decl.append(f"double {self.own_state[0]}_new[N]; /* {self.own_state[1]} */")
        decl.append("int i, r;" if self.diagonal else "int i, j, r;")
        return "\n".join(f"    {d}" for d in decl)

    def _step_entry(self) -> str:
        """The signature of ``step``, its declarations, the arguments, the start-up on the first
        good sample, and the checks of the reference and of the measurement (in the order of
        ``step_packed``)."""
        P, p = self.P, self.prefix
        return f"""
int {p}_step({p}_state *st, const double q[N], const double *dq, const double q_d[N],
{" " * (len(p) + 10)}const double dq_d[N], const double ddq_d[N], double tau[N])
{{
{self._step_declarations()}

    if (st == 0 || q == 0 || q_d == 0 || dq_d == 0 || ddq_d == 0 || tau == 0)
        return {P}_BAD_ARGUMENT;
    if (st->expired) return {P}_HOLD_EXPIRED;
    if (!st->started) {{
        /* Start up at the first finite position; before it there is nothing to hold. */
        if (!all_finite(q)) return {P}_BAD_MEASUREMENT;
        {p}_reset(st, q);
    }}
    p = &st->p;
    if (!all_finite(q_d) || !all_finite(dq_d) || !all_finite(ddq_d))
        return {self._refuse("BAD_REFERENCE")};
    if (!all_finite(q) || (dq != 0 && !all_finite(dq)))
        return {self._refuse("BAD_MEASUREMENT")};
"""

    def _differences(self) -> tuple[str, str]:
        """The C expressions of the backward-difference velocity [rad/s] and of the error
        ``e = q_d - q`` [rad] of joint ``i``, wrapped for a continuous joint."""
        if self.wrapped:
            return ("difference(q[i], st->q_prev[i], p->wrap[i]) / p->dt",
                    "difference(q_d[i], q[i], p->wrap[i])")
        return "(q[i] - st->q_prev[i]) / p->dt", "q_d[i] - q[i]"

    def _step_estimates(self) -> str:
        """The velocity estimate, the delayed acceleration ``ddq(k-L)`` [rad/s^2] (optionally
        low-passed; its history is pushed at the commit) and the TDE of eq. (4),
        ``h = tau(k-L) - M_bar ddq(k-L)`` [N m]."""
        velocity, _error = self._differences()
        if self.diagonal:
            tde = "        h[i] = st->tau_hist[L - 1][i] - (0.0 + p->M_bar[i] * ddq_L[i]);"
            diag_note = ("    /* M_bar is diagonal: 0.0 + m x is what the full row sum gives for "
                         "finite x. */\n")
        else:
            tde = """\
        acc = 0.0;
        for (j = 0; j < N; ++j) acc += p->M_bar[i][j] * ddq_L[j];
        h[i] = st->tau_hist[L - 1][i] - acc;"""
            diag_note = ""
        delayed = ("filt[i]; /* L = 1: this sample's */" if self.L == 1 else
                   "st->ddq_hist[L - 2][i]; /* after the push: row L - 1 */")
        return f"""
    for (i = 0; i < N; ++i)
        w[i] = dq != 0 ? dq[i] : {velocity};

    /* Delayed acceleration, eq. (4): ddq(k-1) = (dq(k) - dq(k-1)) / dt, optionally
     * low-passed; ddq(k-L) is what the history holds once ddq(k-1) is pushed into it. */
    for (i = 0; i < N; ++i) {{
        dq_old = st->first ? w[i] : st->dq_prev[i];
        ddq_raw = (w[i] - dq_old) / p->dt;
        filt[i] = st->ddq_filt[i] + p->alpha * (ddq_raw - st->ddq_filt[i]);
        ddq_L[i] = {delayed}
    }}

{diag_note}    /* TDE, eq. (4): h = tau(k-L) - M_bar ddq(k-L). */
    for (i = 0; i < N; ++i) {{
{tde}
    }}
"""

    def _step_law(self) -> str:
        """The loop over the joints that evaluates the law (:meth:`_law`) on the errors
        ``e`` [rad] and ``de`` [rad/s]."""
        _velocity, error = self._differences()
        adaptive = LAWS[self.law].adaptive
        k_out = "K = st->K_next[i];\n        " if adaptive else ""
        return f"""
    for (i = 0; i < N; ++i) {{
        e = {error};
        de = dq_d[i] - w[i];
        {k_out}{self._law().lstrip()}
    }}
"""

    def _step_torque(self) -> str:
        """The torque ``tau = M_bar v + h`` [N m] (PID: its own ``v``, and no TDE: ``h`` is
        NaN), limited to ``tau_max`` when exported with a limit (as ``laws.clamp``: a NaN
        passes, for the check to refuse)."""
        if self.pid:
            torque = """\
        u[i] = v[i]; /* PID's torque [N m]; it has no TDE */
        h[i] = NAN;"""
        elif self.diagonal:
            torque = "        u[i] = (0.0 + p->M_bar[i] * v[i]) + h[i];"
        else:
            torque = """\
        acc = 0.0;
        for (j = 0; j < N; ++j) acc += p->M_bar[i][j] * v[j];
        u[i] = acc + h[i];"""
        clamp = """
        /* Actuator limit: the TDE must see the torque actually applied, or it winds up. */
        if (u[i] > p->tau_max[i]) u[i] = p->tau_max[i];
        else if (u[i] < -p->tau_max[i]) u[i] = -p->tau_max[i];""" if self.limited else ""
        return f"""
    for (i = 0; i < N; ++i) {{
{torque}{clamp}
    }}
"""

    def _refuse(self, code: str) -> str:
        """What ``step`` returns for a refused sample: ``hold`` holds (bounded), ``raise``
        returns ``code``; nothing else changes either way."""
        return "hold(st, tau)" if self.hold else f"{self.P}_{code}"

    def _step_check(self) -> str:
        """The check of ``step_packed``'s ``_result_finite``: the torque, the velocity and
        acceleration estimates, the TDE, ``s`` (sliding laws) and the next ``K_hat`` must be
        finite, and the torque within the limit (which also refuses a limit retuned to NaN);
        with a diagonal ``M_bar`` (and more than one joint) the bracket ``v`` too, as the
        NaN of ``0 * inf`` in Python's full row sum refuses it; else the step is refused
        before anything is committed."""
        terms = ["!isfinite(u[i])", "!isfinite(w[i])", "!isfinite(filt[i])"]
        if LAWS[self.law].tde:
            terms.append("!isfinite(h[i])")
        if LAWS[self.law].sliding or self.sta:
            terms.append("!isfinite(s[i])")
        if self.own_state:
            terms.append(f"!isfinite({self.own_state[0]}_new[i])")
        if LAWS[self.law].adaptive:
            terms.append("!isfinite(K_new[i])")
        if self.limited:
            terms.append("!(fabs(u[i]) <= p->tau_max[i])")
        if self.diagonal and self.n > 1 and not self.pid:
            # Python's row sum multiplies v[j] by the zeros off the diagonal: a non-finite
            # v[j] makes the torque of every other joint NaN (0 * inf), which it refuses.
            # (PID's torque is its v, joint by joint: no row sum.)
            terms.append("!isfinite(v[i])")
        cond = ""
        for k, term in enumerate(terms):
            sep = "" if k == 0 else (" ||\n            " if k % 3 == 0 else " || ")
            cond += sep + term
        return f"""
    /* A huge but finite measurement can overflow the law: refuse the step, as Python undoes
     * it, before anything is committed. */
    for (i = 0; i < N; ++i)
        if ({cond})
            return {self._refuse("NOT_FINITE")};
"""

    def _step_commit(self) -> str:
        """The accepted sample into the state: the histories of ``ddq`` and ``tau`` pushed,
        the measurement, the estimates and the signals kept, the torque written."""
        adaptive = LAWS[self.law].adaptive
        k_hat = ("st->K_hat[i] = st->K_next[i]; /* the gain used at this sample */\n"
                 "        st->K_next[i] = K_new[i];" if adaptive else "st->K_hat[i] = NAN;")
        field = self.own_state[0] if self.own_state else ""
        sta_commit = f"\n        st->{field}[i] = {field}_new[i];" if self.own_state else ""
        return f"""
    for (r = L - 1; r > 0; --r)
        for (i = 0; i < N; ++i) {{
            st->ddq_hist[r][i] = st->ddq_hist[r - 1][i];
            st->tau_hist[r][i] = st->tau_hist[r - 1][i];
        }}
    for (i = 0; i < N; ++i) {{
        st->ddq_filt[i] = filt[i];
        st->ddq_hist[0][i] = filt[i];
        st->tau_hist[0][i] = u[i];
        st->q_prev[i] = q[i];
        st->dq_prev[i] = w[i];
        st->tau[i] = u[i];
        st->s[i] = s[i];
        st->h_hat[i] = h[i];
        {k_hat}{sta_commit}
        tau[i] = u[i];
    }}
    st->first = 0;
    st->held_run = 0;
    st->samples += 1;
    return {self.P}_OK;
}}
"""

    # -- the replay program -------------------------------------------------------------------
    def replay(self) -> str:
        P, p = self.P, self.prefix
        return f"""\
/* replay.c: run {p} on logged samples, exported by tdcontrol {self.version}.
 *
 *     replay [--codes] < samples.txt
 *
 * Reads standard input line by line, one sample per line of 1 + 5 x {P}_N numbers:
 *     t  q[N]  dq[N]  q_d[N]  dq_d[N]  ddq_d[N]
 * where dq is all "nan" for "velocity from backward differences of q" (blank lines are
 * skipped). The controller starts from {p}_init(), as a fresh Controller does: its first
 * step with a finite q performs the start-up.
 *
 * Prints the torque of each sample as one line of N numbers (%.17g) and stops at the first
 * sample the controller refuses (exit 3, the line and the reason on standard error). With
 * --codes, prints for every sample the return code of {p}_step() and the N torques it wrote
 * ("nan" where it wrote none), and goes on after a refused sample.
 * Exit status: 0 done, 2 malformed input (the line and the expected count named) or usage,
 * 3 a sample refused (without --codes).
 *
 * Build: cc -std=c99 -O2 -ffp-contract=off -Wall -Wextra -Werror *.c -lm -o replay */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "{p}.h"

#define N {P}_N
#define COLUMNS (1 + 5 * N)
#define LINE_CHARS (256 + 64 * COLUMNS)

static char line[LINE_CHARS + 2];

static int is_space(char c)
{{
    return c == ' ' || c == '\\t' || c == '\\r' || c == '\\n' || c == '\\v' || c == '\\f';
}}

/* The numbers of one line into x (at most COLUMNS of them kept): how many there are, or -1
 * when a column is not a number (its 1-based index in *bad). */
static long parse_line(const char *text, double *x, long *bad)
{{
    long m = 0;
    const char *s = text;
    char *end;
    double value;
    for (;;) {{
        while (is_space(*s)) ++s;
        if (*s == '\\0') return m;
        value = strtod(s, &end);
        if (end == s || !(is_space(*end) || *end == '\\0')) {{
            *bad = m + 1;
            return -1;
        }}
        if (m < COLUMNS) x[m] = value;
        ++m;
        s = end;
    }}
}}

""" + self._replay_main()

    def _replay_main(self) -> str:
        """``replay.c``'s reasons and ``main``: read, check the column count, step, print."""
        P, p = self.P, self.prefix
        return f"""\
static const char *reason(int code)
{{
    switch (code) {{
    case {P}_BAD_MEASUREMENT: return "non-finite measurement (q or dq)";
    case {P}_BAD_REFERENCE: return "non-finite reference (q_d, dq_d or ddq_d)";
    case {P}_NOT_FINITE: return "the law's result is not finite (a huge measurement); undone";
    case {P}_HOLD_EXPIRED: return "more than {P}_MAX_HELD consecutive samples held";
    case {P}_BAD_ARGUMENT: return "a NULL argument";
    default: return "unknown return code";
    }}
}}

int main(int argc, char **argv)
{{
    {p}_state st;
    double x[COLUMNS], tau[N];
    const double *q = x + 1, *dq = x + 1 + N, *q_d = x + 1 + 2 * N, *dq_d = x + 1 + 3 * N,
                 *ddq_d = x + 1 + 4 * N;
    long k = 0, got, bad = 0;
    size_t len;
    int i, code, measured, codes = 0;

    if (argc == 2 && strcmp(argv[1], "--codes") == 0) {{
        codes = 1;
    }} else if (argc != 1) {{
        fprintf(stderr, "usage: replay [--codes] < samples.txt\\n");
        return 2;
    }}
    {p}_init(&st);
    while (fgets(line, sizeof line, stdin) != NULL) {{
        ++k;
        len = strlen(line);
        if ((len == 0 || line[len - 1] != '\\n') && !feof(stdin)) {{
            fprintf(stderr, "replay: line %ld: longer than %d characters or not text\\n", k,
                    LINE_CHARS);
            return 2;
        }}
        got = parse_line(line, x, &bad);
        if (got == 0) continue;
        if (got < 0) {{
            fprintf(stderr, "replay: line %ld: column %ld is not a number\\n", k, bad);
            return 2;
        }}
        if (got != COLUMNS) {{
            fprintf(stderr, "replay: line %ld: expected 1 + 5 x %d = %d numbers "
                    "(t q dq q_d dq_d ddq_d), got %ld\\n", k, N, COLUMNS, got);
            return 2;
        }}
        measured = 0;
        for (i = 0; i < N; ++i) {{
            if (!isnan(dq[i])) measured = 1;
            tau[i] = NAN;
        }}
        code = {p}_step(&st, q, measured ? dq : NULL, q_d, dq_d, ddq_d, tau);
        if (codes) {{
            printf("%d", code);
            for (i = 0; i < N; ++i) printf(" %.17g", tau[i]);
            putchar('\\n');
            continue;
        }}
        if (code != {P}_OK && code != {P}_HELD) {{
            fprintf(stderr, "replay: line %ld (t = %.17g s): %s (code %d)\\n", k, x[0],
                    reason(code), code);
            return 3;
        }}
        for (i = 0; i < N; ++i) printf(i ? " %.17g" : "%.17g", tau[i]);
        putchar('\\n');
    }}
    if (ferror(stdin)) {{
        fprintf(stderr, "replay: error reading standard input after line %ld\\n", k);
        return 2;
    }}
    return 0;
}}
"""

    # -- the README ---------------------------------------------------------------------------
    def readme(self) -> str:
        """The text of ``README.md``: what was exported, how to build it, the interface, two
        ways of calling it from a control loop, and the memory and cost of a step."""
        return (self._readme_intro() + self._readme_interface() + self._readme_posix_loop()
                + self._readme_ros2() + self._readme_cost())

    def _readme_intro(self) -> str:
        """The title, the files, how to build them bit-exact, and the flags refused."""
        p = self.prefix
        return f"""\
# {p}: {self.title()}

Exported by tdcontrol {self.version} from

    {self.ctrl!r}

| file | what |
|---|---|
| `{p}.h`, `{p}.c` | the controller: C99, no allocation, no mutable global, only `<math.h>`; \
`extern "C"` guards in the header for C++ |
| `replay.c` | reads logged samples on standard input, prints the torques (checks the export) |

Build and check:

    cc -std=c99 -O2 -ffp-contract=off -Wall -Wextra -Werror *.c -lm -o replay

## Building for a motor controller

Flags that keep the torques equal to tdcontrol's `Controller.step` to the last bit:

* `-std=c99` (or `-std=c11`), any `-O` level, and no contraction of multiply-adds:
  `-ffp-contract=off` (the default of `-std=c99` with GCC; clang honours the
  `#pragma STDC FP_CONTRACT OFF` in `{p}.c`). A `-march` with FMA under `-std=gnu99` and the
  default `-ffp-contract=fast` fuses them and changes the last bits.
* 64-bit x86 and AArch64 use SSE2 / NEON doubles. On 32-bit x86 the x87 unit computes in
  80 bits and the torques differ in the last bit: add `-msse2 -mfpmath=sse`, which agree.
  (Keep `-std=c99` there: it rounds every assignment to double, so the finiteness checks see
  the stored values.)

Refused: `{p}.c` stops the build with `#error` under `-ffast-math`, `-Ofast`,
`-ffinite-math-only` (GCC, clang) and `/fp:fast` (MSVC). They let the compiler assume every
number finite and delete the checks that keep a bad sample from the motors.

The gains sit in one `static const` table of `{p}.c` as exact hexadecimal constants;
`{p}_init()` copies them into `st.p`, where they may be changed at run time.

"""

    def _readme_interface(self) -> str:
        """``init``, ``reset``, ``step`` with the units of its arguments, the sample period [s],
        the return codes on every fault path, and the signals for logging."""
        P, p = self.P, self.prefix
        policy = (f"`hold`: a refused sample writes the last torque again and returns "
                  f"`{P}_HELD`, for at most `{P}_MAX_HELD` = {self.max_held} consecutive "
                  f"samples; the next one returns `{P}_HOLD_EXPIRED`, as does every step "
                  f"after it until `{p}_reset()`: stop the motors." if self.hold else
                  f"`raise`: a refused sample returns its code (`{P}_BAD_MEASUREMENT`, "
                  f"`{P}_BAD_REFERENCE`, `{P}_NOT_FINITE`); the caller decides (stop, or "
                  "hold the last torque)")
        return f"""\
## Interface

* `{p}_init(&st)`: load the gains. The first `{p}_step()` with a finite `q` then performs
  the start-up at that position (`q(-1) = q(0)`, `tau(-1) = 0`, `K_hat(0) = K0`);
  `{p}_reset(&st, q0)` does it explicitly, e.g. when the robot is re-enabled (it returns
  `{P}_BAD_MEASUREMENT` and changes nothing for a non-finite `q0`).
* `{p}_step(&st, q, dq, q_d, dq_d, ddq_d, tau)`: one sample. `q` [rad], `dq` [rad/s] or
  `NULL` (velocity from backward differences of `q`, the paper's choice), the reference, and
  the torque `tau` [N m] written. Call it every {float(self.ctrl.dt)!r} s: the gains, the
  TDE delay `L` = {self.L} sample(s) and the differences assume that period.
* Policy {policy}
* Signals for logging: `st.s`, `st.h_hat`, `st.K_hat` (NaN where the law has none);
  `st.samples` (64 bits) and `st.held` count the good and the held samples.

## Every fault path

`{p}_step()` writes `tau` only when it returns `{P}_OK` or `{P}_HELD`, and then every torque is
finite and within `tau_max`. On any other code it writes nothing and changes nothing, as
`Controller.step` raises and leaves its state as it was.

{self._readme_codes()}

"""

    def _readme_codes(self) -> str:
        """The table of the return codes of ``step`` and when each is returned."""
        P, p = self.P, self.prefix
        rows = [
            ("OK", 0, "a good sample"),
            ("BAD_MEASUREMENT", 1, "a non-finite `q` or `dq` (`raise`), or any step before the "
             "first finite `q` (both policies: nothing to hold yet; Python raises too)"),
            ("HELD", 2, "`hold`: a non-finite measurement or reference, or a non-finite "
             "result; the last torque again"),
            ("BAD_ARGUMENT", 3, "a `NULL` pointer other than `dq`"),
            ("BAD_REFERENCE", 4, "a non-finite `q_d`, `dq_d` or `ddq_d` (`raise`)"),
            ("NOT_FINITE", 5, "finite inputs so large that the torque, an estimate, `s` or "
             "`K_hat` is not finite, or a torque outside a limit retuned to NaN (`raise`): "
             "the step is undone"),
            ("HOLD_EXPIRED", 6, f"`hold`: more than `{P}_MAX_HELD` consecutive samples "
             f"held; until `{p}_reset()`"),
        ]
        return "| code | when |\n|---|---|\n" + "".join(
            f"| `{P}_{name}` ({code}) | {when} |\n" for name, code, when in rows)

    def _readme_posix_loop(self) -> str:
        """Calling ``step`` from a 1 kHz loop (``clock_nanosleep``, POSIX)."""
        P, p = self.P, self.prefix
        return f"""\
## From a 1 kHz loop (POSIX)

```c
#include <time.h>
#include "{p}.h"

void control_loop(void)
{{
    {p}_state st;
    double q[{P}_N], q_d[{P}_N], dq_d[{P}_N], ddq_d[{P}_N], tau[{P}_N];
    struct timespec next;
    int code;
    {p}_init(&st);
    clock_gettime(CLOCK_MONOTONIC, &next);
    for (;;) {{
        read_encoders(q);                       /* your driver */
        reference(next, q_d, dq_d, ddq_d);      /* your trajectory */
        code = {p}_step(&st, q, NULL, q_d, dq_d, ddq_d, tau);
        if (code == {P}_OK || code == {P}_HELD)
            write_torques(tau);
        else
            safe_stop();                        /* no torque was written */
        next.tv_nsec += 1000000L;               /* 1 ms */
        if (next.tv_nsec >= 1000000000L) {{ next.tv_nsec -= 1000000000L; ++next.tv_sec; }}
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
    }}
}}
```

"""

    def _readme_ros2(self) -> str:
        """Calling ``step`` from a ros2_control controller's ``update()`` at the exported rate
        [Hz]."""
        P, p = self.P, self.prefix
        return f"""\
## From a ros2_control controller's `update()`

```cpp
#include "{p}.h"  // extern "C" inside: link {p}.c compiled as C

controller_interface::CallbackReturn MyController::on_activate(const rclcpp_lifecycle::State &)
{{
  {p}_init(&st_);  // member: {p}_state st_;
  return controller_interface::CallbackReturn::SUCCESS;
}}

controller_interface::return_type MyController::update(const rclcpp::Time & time,
                                                       const rclcpp::Duration &)
{{
  double q[{P}_N], dq[{P}_N], tau[{P}_N];
  for (int i = 0; i < {P}_N; ++i) {{
    q[i] = state_interfaces_[2 * i].get_value();       // position
    dq[i] = state_interfaces_[2 * i + 1].get_value();  // velocity
  }}
  reference_at(time, q_d_, dq_d_, ddq_d_);  // your trajectory
  const int code = {p}_step(&st_, q, dq, q_d_, dq_d_, ddq_d_, tau);
  if (code != {P}_OK && code != {P}_HELD)
    return controller_interface::return_type::ERROR;  // no torque written
  for (int i = 0; i < {P}_N; ++i) command_interfaces_[i].set_value(tau[i]);
  return controller_interface::return_type::OK;
}}
```

Run the controller manager at the exported rate (`update_rate` = {round(1.0 / self.ctrl.dt)} Hz);
pass `NULL` instead of `dq` to use backward differences as the paper does.

"""

    def _readme_cost(self) -> str:
        """The state's size [bytes on LP64] and the worst-case operations of a step."""
        p, n = self.prefix, self.n
        return f"""\
## Memory and cost

* State: one `{p}_state` of {self.state_doubles} doubles (gains included) and its counters
  and flags: {self.state_bytes} bytes on a 64-bit (LP64) target; no other memory, no stack
  arrays beyond {self.stack_doubles} doubles in `{p}_step()`.
* Worst-case step (a good measurement): {self.flops} floating-point additions, subtractions,
  multiplications and divisions, {self.pow_calls} calls of `pow`, and about {8 * n} comparisons
  for {n} joint(s). A held step copies {n} torques.
"""

def replay_input(t, q, dq, q_d, dq_d, ddq_d) -> str:
    """The standard input of the generated ``replay`` program for logged samples.

    Args:
        t: sample times [s], shape (N,).
        q: measured positions [rad], shape (N, n).
        dq: measured velocities [rad/s], shape (N, n), or None for backward differences
            (written as ``nan``).
        q_d, dq_d, ddq_d: the reference, shape (N, n) each.

    Returns:
        One line per sample, every number written so that it reads back exactly.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2:
        raise v.ShapeError(f"replay_input.q: expected shape (N, n), got {q.shape}",
                           owner="replay_input", name="q", value=q.shape)
    dq = np.full(q.shape, np.nan) if dq is None else np.asarray(dq, dtype=float)
    cols = [np.asarray(t, dtype=float)[:, None], q, dq] + [
        np.asarray(x, dtype=float) for x in (q_d, dq_d, ddq_d)]
    for name, x in zip(("t", "q", "dq", "q_d", "dq_d", "ddq_d"), cols, strict=True):
        if x.shape[0] != q.shape[0] or (name != "t" and x.shape != q.shape):
            raise v.ShapeError(f"replay_input.{name}: expected {q.shape[0]} rows of "
                               f"{1 if name == 't' else q.shape[1]} values, got shape {x.shape}",
                               owner="replay_input", name=name, value=x.shape)
    table = np.hstack(cols)
    return "".join(" ".join(repr(float(x)) for x in row) + "\n" for row in table)

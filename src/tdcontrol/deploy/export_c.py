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
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _atomic
from .. import _validate as v
from ..controllers import Controller, registry
from ..controllers import kernels as K
from ..controllers.laws import ANTSM_SIGN_TITLE, LAW_ANTSM, LAW_CNTSM, LAW_NTSM, LAW_TDC, LAWS
from ..errors import ParameterError, ParameterTypeError

__all__ = ["export_c", "CExport", "EXPORTABLE", "replay_input"]

_OWN = "export_c"

#: The laws of :data:`~tdcontrol.controllers.laws.LAWS` this generator writes, by their codes:
#: the one table of what the C export knows. A law not in it (the model-based baseline, or a
#: law added to ``LAWS`` later) is refused with a :class:`ParameterError`, by name and as an
#: object, through :data:`EXPORTABLE`.
_C_LAWS = frozenset({LAW_TDC, LAW_NTSM, LAW_CNTSM, LAW_ANTSM})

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
                f"{_OWN}.controller must be a controller of the TDC family "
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
                       (*registry.parameters(name), "dt", "on_bad_measurement"))
    if dt is not None:
        params["dt"] = dt
        params.setdefault("L", dt)
    return registry.build(name, n, **params)


def export_c(controller, out_dir, *, n: int | None = None, dt: float | None = None,
             params: dict | None = None) -> CExport:
    """Write ``tdc_NAME.h``, ``tdc_NAME.c``, ``replay.c`` and ``README.md`` into ``out_dir``.

    Args:
        controller: a :class:`~tdcontrol.controllers.TDC`, ``NTSM``, ``CNTSM`` or ``ANTSM``
            object, or one of the names ``"tdc"``, ``"ntsm"``, ``"cntsm"``, ``"antsm"``.
        out_dir: the folder to write (created if missing; files of the same name replaced).
        n: number of joints of a controller given by name (default 2).
        dt: sample period [s] of a controller given by name (default the class's, 1 ms); the TDE
            delay ``L`` defaults to one sample of it.
        params: the gains of a controller given by name, as the class's keyword arguments.

    Returns:
        A :class:`CExport` with the paths written and the code's size and cost.

    Raises:
        ParameterError: an unknown name or gain, or a controller outside the TDC family.
    """
    ctrl = _make_controller(controller, n, dt, params)
    gen = _Generator(ctrl)
    out = Path(out_dir)
    header = _atomic.write_text(out / f"{gen.prefix}.h", gen.header())
    source = _atomic.write_text(out / f"{gen.prefix}.c", gen.source())
    replay = _atomic.write_text(out / "replay.c", gen.replay())
    readme = _atomic.write_text(out / "README.md", gen.readme())
    code = header.read_text() + source.read_text()
    return CExport(header=header, source=source, replay=replay, readme=readme,
                   prefix=gen.prefix, lines=code.count("\n"), bytes=len(code.encode()),
                   flops=gen.flops, pow_calls=gen.pow_calls, state_doubles=gen.state_doubles)


def _c_double(x: float) -> str:
    """An exact C99 literal of ``x`` (hexadecimal), with its decimal value as a comment."""
    x = float(x)
    if not np.isfinite(x):  # never a gain: validated finite (an absent torque limit is omitted)
        raise ParameterError(f"{_OWN}: cannot write the non-finite constant {x!r}",
                             owner=_OWN, name="params", value=x)
    return f"{x.hex()} /* {x!r} */"


class _Generator:
    """The C text of one controller (see the module docstring)."""

    def __init__(self, ctrl: Controller):
        self.ctrl = ctrl
        self.n = ctrl.n
        self.L = ctrl.delay_samples
        self.law = int(ctrl.icfg[0])
        self.sign = self.law == LAW_ANTSM and int(ctrl.icfg[1]) == K.SWITCH_SIGN
        self.hold = int(ctrl.icfg[3]) == K.BAD_HOLD
        m = np.asarray(ctrl.M_bar)
        self.diagonal = bool(np.array_equal(m, np.diag(np.diag(m))))
        self.limited = ctrl.tau_max is not None
        # Continuous joints: errors and differences wrapped to (-pi, pi] (gain row G_WRAP).
        self.wrapped = bool(np.any(np.asarray(ctrl.gains[K.G_WRAP]) != 0.0))
        self.prefix = f"tdc_{ctrl.name}"
        self.P = self.prefix.upper()
        self.version = importlib.metadata.version("tdcontrol")
        self.flops, self.pow_calls = self._operation_count()
        self.state_doubles = self._state_doubles()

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
        # q_prev, dq_prev, ddq_filt, K_next, tau, s, h_hat, K_hat; ddq and tau histories.
        return gains + 8 * n + 2 * self.L * n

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
        return f"""\
/* {p}.h: {self.title()},
 * {n} joint(s), exported by tdcontrol {self.version}. See README.md beside this file.
 *
 * Call {p}_init() once, then {p}_step() every sample period; the first step (or
 * {p}_reset()) performs the start-up of the simulator: q(-1) = q(0), tau(-1) = 0,
 * K_hat(0) = K0. */
#ifndef {P}_H
#define {P}_H

#define {P}_N {n} /* joints */
#define {P}_L {self.L} /* TDE delay L [samples] */
#define {P}_DT {float(self.ctrl.dt)!r} /* sample period [s] the gains were exported for */

/* Return codes of {p}_step(). */
#define {P}_OK 0
#define {P}_BAD_MEASUREMENT 1 /* a non-finite q or dq: nothing changed, no torque written */
#define {P}_HELD 2 /* a non-finite q or dq: the last torque repeated */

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
    double K_hat[{P}_N]; /* adaptive gain used at the last sample (NaN: not adaptive) */
    unsigned long samples; /* samples processed */
    unsigned long held; /* bad measurements held */
    int started; /* the start-up has run */
}} {p}_state;

/* Load the exported gains; the next {p}_step() performs the start-up. */
void {p}_init({p}_state *st);

/* Start-up at the position q0 [rad] (Controller.reset(q0)); keeps st->p. */
void {p}_reset({p}_state *st, const double q0[{P}_N]);

/* One control sample: the measured position q [rad], the measured velocity dq [rad/s] or
 * NULL (backward differences of q), the reference q_d [rad], dq_d [rad/s], ddq_d [rad/s^2];
 * writes the torque tau [N m]. Returns {P}_OK, {P}_BAD_MEASUREMENT or {P}_HELD. */
int {p}_step({p}_state *st, const double q[{P}_N], const double *dq,
{" " * (len(p) + 10)}const double q_d[{P}_N], const double dq_d[{P}_N],
{" " * (len(p) + 10)}const double ddq_d[{P}_N], double tau[{P}_N]);

#endif /* {P}_H */
"""

    # -- the source ---------------------------------------------------------------------------
    def _gain_table(self) -> str:
        ctrl, n = self.ctrl, self.n
        lines = [f"    {_c_double(ctrl.fcfg[0])}, /* dt */",
                 f"    {_c_double(ctrl.fcfg[1])}, /* alpha */"]
        for name, row, _unit in self.gain_rows():
            vals = ", ".join(_c_double(x) for x in ctrl.gains[row])
            lines.append(f"    {{{vals}}}, /* {name} */")
        m = np.asarray(ctrl.M_bar)
        if self.diagonal:
            lines.append(f"    {{{', '.join(_c_double(x) for x in np.diag(m))}}}, /* M_bar */")
        else:
            rows = ",\n     ".join("{" + ", ".join(_c_double(x) for x in m[i]) + "}"
                                   for i in range(n))
            lines.append(f"    {{{rows}}}, /* M_bar */")
        return "\n".join(lines)

    def _law(self) -> str:
        """The bracket ``v`` of the law for joint ``i`` and the adaptive update."""
        if self.law == LAW_TDC:
            return """\
        /* eq. (6): linear error dynamics */
        v[i] = ddq_d[i] + p->kp[i] * e + p->kd[i] * de;
        s[i] = NAN;"""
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
        K_new = K + p->dt * p->eta[i] * sgn(fabs(s[i]) - p->Delta[i]);
        K_new = (p->K_min[i] > K_new) ? p->K_min[i] : K_new;
        st->K_next[i] = (p->K_max[i] < K_new) ? p->K_max[i] : K_new;"""
        return text

    def source(self) -> str:
        """The text of ``tdc_NAME.c``: the head with the gain table, the helpers the law needs,
        ``init`` and ``reset``, and the step function (see :meth:`_step`)."""
        return self._source_head() + self._helpers() + self._init_and_reset() + self._step()

    def _source_head(self) -> str:
        """The file comment, the includes, the size macros and the ``static const`` table of
        the exported gains."""
        P, p = self.P, self.prefix
        return f"""\
/* {p}.c: {self.title()},
 * exported by tdcontrol {self.version} from
 * {self.ctrl!r}
 *
 * This file follows tdcontrol.controllers.kernels.controller_step operation by operation.
 * Build it without contraction of multiply-adds (-ffp-contract=off, the default of -std=c99
 * with GCC; never -ffast-math) for torques identical to the simulator's. */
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
        docs/reproduction.md item 5, ``q(-1) = q(0)``, ``tau(-1) = 0``, ``K_hat(0) = K0``."""
        p = self.prefix
        k_reset = ("st->K_next[i] = st->p.K0[i];" if LAWS[self.law].adaptive else
                   "st->K_next[i] = 0.0; /* no adaptive gain (K0 = 0) */")
        return f"""
static int all_finite(const double *x)
{{
    int i;
    for (i = 0; i < N; ++i)
        if (!isfinite(x[i])) return 0;
    return 1;
}}

void {p}_init({p}_state *st)
{{
    st->p = GAINS;
    st->started = 0;
}}

void {p}_reset({p}_state *st, const double q0[N])
{{
    int i, r;
    for (i = 0; i < N; ++i) {{
        st->q_prev[i] = q0[i];
        st->dq_prev[i] = 0.0;
        st->ddq_filt[i] = 0.0;
        {k_reset}
        st->tau[i] = 0.0;
        st->s[i] = 0.0;
        st->h_hat[i] = 0.0;
        st->K_hat[i] = NAN;
        for (r = 0; r < L; ++r) {{
            st->ddq_hist[r][i] = 0.0;
            st->tau_hist[r][i] = 0.0;
        }}
    }}
    st->samples = 0;
    st->held = 0;
    st->started = 1;
}}
"""

    # -- the step function --------------------------------------------------------------------
    def _step(self) -> str:
        """``step``, in the order of ``controller_step``: the start-up and the bad-measurement
        policy, the velocity and the delayed acceleration, the TDE of eq. (4), the law, the
        torque [N m] and the histories."""
        return (self._step_entry() + self._step_estimates() + self._step_law()
                + self._step_torque())

    def _step_declarations(self) -> str:
        """The local variables of ``step``: only those this controller uses."""
        decl = ["double v[N]; /* bracket of the law [rad/s^2] */",
                "double w[N]; /* velocity estimate [rad/s] */",
                "double ddq_L[N]; /* ddq(k-L) [rad/s^2] */",
                "double h[N]; /* TDE [N m] */",
                "double s[N];",
                "double e, de, dq_old, ddq_raw, filt, u;"]
        if not self.diagonal:
            decl.append("double acc;")
        if LAWS[self.law].sliding:
            decl.append("double Nt;")
        if LAWS[self.law].adaptive:
            decl.append("double K, K_new;")
        decl.append("int i, r;" if self.diagonal else "int i, j, r;")
        decl.append("int first;")
        return "\n".join(f"    {d}" for d in decl)

    def _bad_measurement(self) -> str:
        """What ``step`` does with a non-finite ``q`` or ``dq``: ``hold`` repeats the last
        torque, ``raise`` changes nothing and returns the error code."""
        P = self.P
        if self.hold:
            return f"""\
        /* on_bad_measurement = "hold": repeat the last torque, state untouched. */
        for (i = 0; i < N; ++i) {{
            tau[i] = st->tau[i];
            st->K_hat[i] = st->K_next[i];
        }}
        st->held += 1;
        return {P}_HELD;"""
        return f"""\
        /* on_bad_measurement = "raise": nothing changes; the caller decides. */
        return {P}_BAD_MEASUREMENT;"""

    def _step_entry(self) -> str:
        """The signature of ``step``, its declarations, the start-up on the first call and the
        check of the measurement."""
        p = self.prefix
        return f"""
int {p}_step({p}_state *st, const double q[N], const double *dq, const double q_d[N],
{" " * (len(p) + 10)}const double dq_d[N], const double ddq_d[N], double tau[N])
{{
    const {p}_params *p = &st->p;
{self._step_declarations()}

    if (!st->started) {p}_reset(st, q);
    if (!all_finite(q) || (dq != 0 && !all_finite(dq))) {{
{self._bad_measurement()}
    }}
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
        low-passed, through its history of ``L`` samples) and the TDE of eq. (4),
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
        return f"""
    first = st->samples == 0;
    for (i = 0; i < N; ++i)
        w[i] = dq != 0 ? dq[i] : {velocity};

    /* Delayed acceleration, eq. (4): ddq(k-1) = (dq(k) - dq(k-1)) / dt, optionally
     * low-passed, pushed into the history so that ddq(k-L) is its last row. */
    for (r = L - 1; r > 0; --r)
        for (i = 0; i < N; ++i) st->ddq_hist[r][i] = st->ddq_hist[r - 1][i];
    for (i = 0; i < N; ++i) {{
        dq_old = first ? w[i] : st->dq_prev[i];
        ddq_raw = (w[i] - dq_old) / p->dt;
        filt = st->ddq_filt[i] + p->alpha * (ddq_raw - st->ddq_filt[i]);
        st->ddq_filt[i] = filt;
        st->ddq_hist[0][i] = filt;
        ddq_L[i] = st->ddq_hist[L - 1][i];
    }}

{diag_note}    /* TDE, eq. (4): h = tau(k-L) - M_bar ddq(k-L). */
    for (i = 0; i < N; ++i) {{
{tde}
    }}
"""

    def _step_law(self) -> str:
        """The loop over the joints that evaluates the law (:meth:`_law`) on the errors
        ``e`` [rad] and ``de`` [rad/s] and records ``K_hat`` (NaN for a law without one)."""
        _velocity, error = self._differences()
        adaptive = LAWS[self.law].adaptive
        k_out = "K = st->K_next[i];\n        " if adaptive else ""
        return f"""
    for (i = 0; i < N; ++i) {{
        e = {error};
        de = dq_d[i] - w[i];
        {k_out}{self._law().lstrip()}
        st->K_hat[i] = {"K" if adaptive else "NAN"};
    }}
"""

    def _step_torque(self) -> str:
        """The torque ``tau = M_bar v + h`` [N m], limited to ``tau_max`` when exported with a
        limit, and the push of the sample into the histories of ``tau`` and ``q``."""
        if self.diagonal:
            torque = "        u = (0.0 + p->M_bar[i] * v[i]) + h[i];"
        else:
            torque = """\
        acc = 0.0;
        for (j = 0; j < N; ++j) acc += p->M_bar[i][j] * v[j];
        u = acc + h[i];"""
        clamp = """
        /* Actuator limit: the TDE must see the torque actually applied, or it winds up. */
        if (u > p->tau_max[i]) u = p->tau_max[i];
        else if (u < -p->tau_max[i]) u = -p->tau_max[i];""" if self.limited else ""
        return f"""
    for (i = 0; i < N; ++i) {{
{torque}{clamp}
        tau[i] = u;
        st->h_hat[i] = h[i];
    }}

    for (r = L - 1; r > 0; --r)
        for (i = 0; i < N; ++i) st->tau_hist[r][i] = st->tau_hist[r - 1][i];
    for (i = 0; i < N; ++i) {{
        st->tau_hist[0][i] = tau[i];
        st->q_prev[i] = q[i];
        st->dq_prev[i] = w[i];
        st->tau[i] = tau[i];
        st->s[i] = s[i];
    }}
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
 * Reads whitespace-separated numbers from standard input, one sample per line:
 *     t  q[N]  dq[N]  q_d[N]  dq_d[N]  ddq_d[N]
 * where dq is all "nan" for "velocity from backward differences of q". Prints the torque of
 * each sample as one line of N numbers (%.17g). Resets the controller with the first line's q
 * before the first step, as Controller.reset(q0) does.
 * Exit status: 0 done, 2 malformed input, 3 a non-finite measurement with
 * on_bad_measurement = "raise" (the samples before it are printed).
 *
 * Build: cc -std=c99 -O2 -Wall -Wextra -Werror *.c -lm -o replay */
#include <math.h>
#include <stdio.h>

#include "{p}.h"

#define N {P}_N

static int read_vector(double *x, long line)
{{
    int i;
    for (i = 0; i < N; ++i) {{
        if (scanf("%lf", &x[i]) != 1) {{
            fprintf(stderr, "replay: line %ld: expected 1 + 5 x %d numbers\\n", line, N);
            return 0;
        }}
    }}
    return 1;
}}

int main(void)
{{
    {p}_state st;
    double t, q[N], dq[N], q_d[N], dq_d[N], ddq_d[N], tau[N];
    long k = 0;
    int i, code, measured, got;

    {p}_init(&st);
    for (;;) {{
        got = scanf("%lf", &t);
        if (got == EOF) break;
        if (got != 1) {{
            fprintf(stderr, "replay: line %ld: expected a number\\n", k + 1);
            return 2;
        }}
        if (!read_vector(q, k + 1) || !read_vector(dq, k + 1) || !read_vector(q_d, k + 1)
            || !read_vector(dq_d, k + 1) || !read_vector(ddq_d, k + 1))
            return 2;
        if (k == 0) {p}_reset(&st, q);
        measured = 0;
        for (i = 0; i < N; ++i)
            if (!isnan(dq[i])) measured = 1;
        code = {p}_step(&st, q, measured ? dq : NULL, q_d, dq_d, ddq_d, tau);
        if (code == {P}_BAD_MEASUREMENT) {{
            fprintf(stderr, "replay: line %ld (t = %.17g s): non-finite measurement\\n",
                    k + 1, t);
            return 3;
        }}
        for (i = 0; i < N; ++i) printf(i ? " %.17g" : "%.17g", tau[i]);
        putchar('\\n');
        ++k;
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
        """The title, the files and how to build them bit-exact (no contracted multiply-adds)."""
        p = self.prefix
        return f"""\
# {p}: {self.title()}

Exported by tdcontrol {self.version} from

    {self.ctrl!r}

| file | what |
|---|---|
| `{p}.h`, `{p}.c` | the controller: C99, no allocation, no mutable global, only `<math.h>` |
| `replay.c` | reads logged samples on standard input, prints the torques (checks the export) |

Build and check:

    cc -std=c99 -O2 -Wall -Wextra -Werror *.c -lm -o replay

Compile without contraction of multiply-adds (`-ffp-contract=off`, the default of `-std=c99`
with GCC; never `-ffast-math`): then the torques are those of tdcontrol's `Controller.step` to
the last bit. The gains sit in one `static const` table of `{p}.c` as exact hexadecimal
constants; `{p}_init()` copies them into `st.p`, where they may be changed at run time.

"""

    def _readme_interface(self) -> str:
        """``init``, ``reset``, ``step`` with the units of its arguments, the sample period [s],
        the bad-measurement policy and the signals for logging."""
        P, p = self.P, self.prefix
        policy = ("`hold`: a non-finite `q` or `dq` repeats the last torque and returns "
                  f"`{P}_HELD`" if self.hold else
                  "`raise`: a non-finite `q` or `dq` changes nothing, writes no torque and "
                  f"returns `{P}_BAD_MEASUREMENT`; the caller decides (stop, or hold the last "
                  "torque)")
        return f"""\
## Interface

* `{p}_init(&st)`: load the gains. The first `{p}_step()` then performs the start-up at the
  measured position (`q(-1) = q(0)`, `tau(-1) = 0`, `K_hat(0) = K0`); `{p}_reset(&st, q0)`
  does it explicitly, e.g. when the robot is re-enabled.
* `{p}_step(&st, q, dq, q_d, dq_d, ddq_d, tau)`: one sample. `q` [rad], `dq` [rad/s] or
  `NULL` (velocity from backward differences of `q`, the paper's choice), the reference, and
  the torque `tau` [N m] written. Call it every {float(self.ctrl.dt)!r} s: the gains, the
  TDE delay `L` = {self.L} sample(s) and the differences assume that period.
* Bad measurements, policy {policy}.
* Signals for logging: `st.s`, `st.h_hat`, `st.K_hat` (NaN where the law has none).

"""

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
    {p}_init(&st);
    clock_gettime(CLOCK_MONOTONIC, &next);
    for (;;) {{
        read_encoders(q);                       /* your driver */
        reference(next, q_d, dq_d, ddq_d);      /* your trajectory */
        if ({p}_step(&st, q, NULL, q_d, dq_d, ddq_d, tau) == {P}_BAD_MEASUREMENT)
            safe_stop();
        else
            write_torques(tau);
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
extern "C" {{
#include "{p}.h"
}}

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
  if ({p}_step(&st_, q, dq, q_d_, dq_d_, ddq_d_, tau) == {P}_BAD_MEASUREMENT)
    return controller_interface::return_type::ERROR;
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
        state_bytes = 8 * self.state_doubles + 8 + 8 + 8
        return f"""\
## Memory and cost

* State: one `{p}_state` of {self.state_doubles} doubles (gains included) and three counters:
  {state_bytes} bytes on a 64-bit (LP64) target; no other memory, no stack arrays beyond
  {5 * n} doubles in `{p}_step()`.
* Worst-case step (a good measurement): {self.flops} floating-point additions, subtractions,
  multiplications and divisions, {self.pow_calls} calls of `pow`, and about {4 * n} comparisons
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

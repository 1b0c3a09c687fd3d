"""How a Python real-time loop behaves on this machine: period jitter and step latency.

:func:`rt_check` runs a controller at a fixed rate against a plant stepped in lockstep, as a
robot's control computer would run it: wait for the deadline of sample ``k`` (``t0 + k T`` on
the monotonic clock, sleeping until shortly before it and spinning the rest of the way, because
a sleep alone wakes up tens of microseconds late), read the plant's position, compute the
torque with :meth:`Controller.step`, hand it to the plant, and step the plant by ``T``.

It measures, per sample,

* the **period**: the time between two consecutive wake-ups (ideal: ``T``),
* the **step latency**: the duration of the ``Controller.step`` call,
* the **cycle**: wake-up to the plant having been stepped (controller plus simulated plant),

and counts a **deadline miss** when the torque of a sample is ready more than one period after
the sample's deadline (the next sample then starts late). The deadlines stay on the grid
``t0 + k T``: a sample that is late runs at once and the loop catches up, as a loop on
``clock_nanosleep(TIMER_ABSTIME)`` does, so a long stall shows as one long period followed by
short ones. Optionally the loop runs with the
``SCHED_FIFO`` real-time policy and locked memory (``mlockall``) when the operating system
permits it; the result says what was granted and why not.

The task-space forms (:mod:`tdcontrol.controllers.task_space`) run the same loop with
``space="task"`` (or a task-space controller object): the reference is the end effector's path
on the two-link arm of quintic swings of 0.2 rad about ``q = (0, 1)`` rad, and on a robot the
10 cm circle of ``panda-circle`` through the flange's position at the robot's home pose;
``Controller.step`` is the compiled task-space sample where it applies
(:attr:`~tdcontrol.controllers.task_space.TaskSpaceController.compiled_step`, which the result
reports), and the result carries the task error ``|x_d - x(q)|`` [m] of every sample.

It is a measurement tool: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from .. import _validate as v
from ..controllers import Controller, registry
from ..controllers.task_space import TaskSpaceController
from ..errors import ParameterError, ParameterTypeError
from ..plants import Plant, TwoLinkArm
from ..trajectories import QuinticViaPoints, Sinusoid

__all__ = ["rt_check", "RtCheckResult", "QUANTILES", "MAX_SAMPLES", "SPACES",
           "TASK_CONTROLLERS"]

_OWN = "rt_check"
#: The quantiles reported (as percent) besides the maximum.
QUANTILES = (50.0, 99.0, 99.9)
#: Time before a deadline at which the loop stops sleeping and starts spinning [s].
SPIN_WINDOW = 200e-6
_MCL_CURRENT, _MCL_FUTURE = 1, 2
#: The most samples one run may take (``duration * rate``): 1000 s at 1 kHz. The loop keeps four
#: timings and the reference of every sample in memory (about 200 MB for 7 joints at this bound).
MAX_SAMPLES = 1_000_000
_FIFO_PRIORITY = 80
#: The spaces a controller may act in (``space=``).
SPACES = ("joint", "task")
#: The task-space forms ``rt_check(name, space="task")`` builds by name: the model-free ones
#: (``task-computed-torque`` needs a model; pass it as an object).
TASK_CONTROLLERS = registry.names(space="task", model_free=True)
#: The robots' Cartesian reference: the circle of ``panda-circle`` (radius [m], frequency [Hz],
#: ramp [s]) in the vertical y-z plane through the flange's position at the home pose.
_CIRCLE = {"radius": 0.05, "frequency": 0.5, "ramp": 1.0}
#: The two-link arm's pose [rad] the task-space check's sinusoid is about (elbow bent 1 rad).
_TWO_LINK_TASK_POSE = (0.0, 1.0)


def _stats(us: np.ndarray) -> dict:
    """p50, p99, p99.9 and max of a sample of durations [us]."""
    if us.size == 0:
        return {"p50": math.nan, "p99": math.nan, "p99.9": math.nan, "max": math.nan}
    q = np.percentile(us, QUANTILES)
    return {"p50": float(q[0]), "p99": float(q[1]), "p99.9": float(q[2]),
            "max": float(np.max(us))}


@dataclass(frozen=True, eq=False)
class RtCheckResult:
    """The measurements of one :func:`rt_check` run.

    Attributes:
        controller: the controller's name. plant: the plant's label. n: joints.
        rate: loop rate [Hz]. samples: control samples run.
        period_us: time between consecutive wake-ups [us], shape (samples - 1,).
        step_us: duration of each ``Controller.step`` call [us], shape (samples,).
        cycle_us: wake-up to plant stepped [us], shape (samples,).
        late_us: wake-up minus deadline [us], shape (samples,).
        missed: samples whose torque was ready more than one period after their deadline.
        sched_fifo, mlock: whether the real-time policy and locked memory were in effect.
        notes: what was asked for and not granted, and why.
        status: ``"ok"`` (every sample ran; deadline misses are counted in ``missed``, not
            here), or what stopped the run early (a non-finite plant state).
        space: ``"joint"`` or ``"task"`` (a task-space form ran).
        task_error_m: in task space, ``|x_d - x(q)|`` over the tracked axes at each sample
            [m], shape (samples,); None in joint space.
        compiled_step: in task space, whether ``Controller.step`` ran as one compiled call
            (:attr:`~tdcontrol.controllers.task_space.TaskSpaceController.compiled_step`);
            None in joint space (the joint-space laws always step compiled).
    """

    controller: str
    plant: str
    n: int
    rate: float
    samples: int
    period_us: np.ndarray
    step_us: np.ndarray
    cycle_us: np.ndarray
    late_us: np.ndarray
    missed: int
    sched_fifo: bool = False
    mlock: bool = False
    notes: tuple = ()
    status: str = "ok"
    space: str = "joint"
    task_error_m: np.ndarray | None = None
    compiled_step: bool | None = None

    @property
    def met(self) -> bool:
        """Whether every sample ran and met its deadline (what ``rt-check --strict``
        requires)."""
        return self.status == "ok" and self.missed == 0

    def summary(self) -> dict:
        """One JSON-able document: ``period_us``, ``step_us``, ``cycle_us`` (each ``p50``,
        ``p99``, ``p99.9``, ``max``), ``missed``, the :meth:`verdict`, ``met`` and what
        ran; in task space also ``task_error_m`` (``rms``, ``max``, ``final`` [m]) and
        ``compiled_step``."""
        doc = {
            "controller": self.controller, "plant": self.plant, "n": self.n,
            "rate_hz": self.rate, "samples": self.samples, "status": self.status,
            "verdict": self.verdict(), "met": self.met,
            "period_us": _stats(self.period_us), "step_us": _stats(self.step_us),
            "cycle_us": _stats(self.cycle_us), "missed": self.missed,
            "sched_fifo": self.sched_fifo, "mlockall": self.mlock, "notes": list(self.notes),
            "space": self.space,
        }
        if self.space == "task":
            doc["task_error_m"] = self.task_error()
            doc["compiled_step"] = self.compiled_step
        return doc

    def task_error(self) -> dict | None:
        """In task space, the task error over the run: ``rms``, ``max`` and ``final`` [m]
        (None in joint space; NaN where no sample ran)."""
        e = self.task_error_m
        if e is None:
            return None
        if e.size == 0:
            return {"rms": math.nan, "max": math.nan, "final": math.nan}
        return {"rms": float(np.sqrt(np.mean(e ** 2))), "max": float(np.max(e)),
                "final": float(e[-1])}

    def to_json(self) -> str:
        """:meth:`summary` as a JSON text."""
        return json.dumps(self.summary(), indent=2)

    def verdict(self) -> str:
        """What happened, in a few words: whether every sample ran and how many deadlines
        were missed (``"completed, no deadline missed"``, ``"completed, 3 deadlines
        missed"``, or why the run stopped)."""
        if self.status != "ok":
            return self.status + (f", {self.missed} deadline{'s' if self.missed != 1 else ''} "
                                  "missed before" if self.missed else "")
        if not self.missed:
            return "completed, no deadline missed"
        return f"completed, {self.missed} deadline{'s' if self.missed != 1 else ''} missed"

    def text(self) -> str:
        """A short table for a terminal."""
        rows = [f"rt-check: {self.controller}, {self.n} joints, {self.plant}, "
                f"{self.rate:g} Hz, {self.samples} samples ({self.verdict()})"]
        head = "  [us]      " + "".join(f"{k:>10}" for k in ("p50", "p99", "p99.9", "max"))
        rows.append(head)
        for label, data in (("period", self.period_us), ("step", self.step_us),
                            ("cycle", self.cycle_us)):
            s = _stats(data)
            rows.append(f"  {label:<10}" + "".join(f"{s[k]:>10.1f}" for k in s))
        rows.append(f"  deadline misses: {self.missed} of {self.samples}")
        if self.space == "task":
            e = self.task_error()
            rows.append(f"  task error [m]: rms {e['rms']:.3g}, max {e['max']:.3g}, final "
                        f"{e['final']:.3g}; compiled step: "
                        f"{'yes' if self.compiled_step else 'no (Python path)'}")
        rows.append(f"  SCHED_FIFO: {'yes' if self.sched_fifo else 'no'}, "
                    f"mlockall: {'yes' if self.mlock else 'no'}")
        rows += [f"  note: {note}" for note in self.notes]
        return "\n".join(rows)


def _pick_plant(plant, n):
    """The plant and its label: a Plant, ``"two-link"`` or a robot of the catalogue; ``n``
    (None: any) must match its joints."""
    if plant is not None:
        plant_obj, label = _named_plant(plant)
        if n is not None and plant_obj.n != n:
            raise ParameterError(
                f"{_OWN}.n = {n} does not match the plant {label}, which has {plant_obj.n} "
                f"joints; give n = {plant_obj.n} or leave it out", owner=_OWN, name="n",
                value=n)
        return plant_obj, label
    n = 2 if n is None else n
    if n == 2:
        return TwoLinkArm(), "two-link"
    name = {7: "panda", 6: "ur5"}.get(n)
    if name is None:
        raise ParameterError(
            f"{_OWN}.plant: no built-in plant has n = {n} joints (two-link: 2, ur5: 6, "
            "panda and iiwa: 7); pass a Plant", owner=_OWN, name="plant", value=n)
    return _named_plant(name)


def _named_plant(plant):
    """A Plant object, ``"two-link"`` or a robot name: the plant and its label."""
    if isinstance(plant, Plant):
        return plant, type(plant).__name__
    if not isinstance(plant, str):
        raise ParameterTypeError(
            f"{_OWN}.plant must be a Plant, 'two-link' or a robot name, got "
            f"{type(plant).__name__}", owner=_OWN, name="plant", value=plant)
    if plant == "two-link":
        return TwoLinkArm(), "two-link"
    from ..plants.robots import load  # needs the robots extra; checks the name

    return load(plant), plant


def _suggested_M_bar(plant):
    """A diagonal ``M_bar`` meeting the TDE condition near the start pose of a robot: the
    default (the paper's 0.05 kg m^2 for its small arm) would make a big arm diverge."""
    from ..analysis import suggest_M_bar

    home = np.asarray(plant.home)
    bounds = np.stack([home - 0.3, home + 0.3], axis=1)
    return suggest_M_bar(plant, n_samples=100, bounds=bounds).M_bar


def _check_object(controller, n, dt):
    if controller.n != n:
        raise ParameterError(
            f"{_OWN}.controller has n = {controller.n} joints, the plant {n}",
            owner=_OWN, name="controller", value=controller.n)
    if not math.isclose(controller.dt, dt, rel_tol=1e-12):
        raise ParameterError(
            f"{_OWN}.controller has dt = {v.fmt(controller.dt)} s; rate asks for "
            f"{v.fmt(dt)} s", owner=_OWN, name="controller", value=controller.dt)
    return controller


def _task_controller_for(controller, n, dt, plant, label):
    """The task-space controller: the object as given, or the task-space form of a name on
    the plant's kinematics (default gains, ``dt = L = 1 / rate``; on a robot ``M_bar`` as in
    joint space)."""
    if isinstance(controller, Controller):
        return _check_object(controller, n, dt)
    name = v.check_choice(_OWN, "controller", controller, TASK_CONTROLLERS)
    if not callable(getattr(plant, "kinematics", None)):
        raise ParameterError(
            f"{_OWN}.space = 'task' needs a plant with kinematics (the two-link arm, a MuJoCo "
            f"plant or a robot of the catalogue); {label} has none: pass a task-space "
            "controller object", owner=_OWN, name="space", value="task")
    params = {"dt": dt, "L": dt}
    if not isinstance(plant, TwoLinkArm):
        params["M_bar"] = _suggested_M_bar(plant)
    return registry.build_task_space(name, plant.kinematics(), **params)


def _joint_trajectory(plant, n: int) -> Sinusoid:
    """The joint-space reference of the check: 0.2 rad at 0.5 Hz about the plant's home pose
    (zero without one)."""
    home = np.asarray(getattr(plant, "home", np.zeros(n)), dtype=float)
    return Sinusoid(0.2, 0.5, offset=home)


def _task_reference(ctrl, plant, t_grid):
    """The start pose and the Cartesian reference ``(samples, 3, 3)`` of a task-space run on
    the controller's kinematics: on the two-link arm the tip path of quintic swings of 0.2 rad
    of both joints about ``q = (0, 1)`` rad (at rest every 2 s, held after 10 s), on a robot
    the circle of ``panda-circle`` through the flange's position at its home pose."""
    from ..cartesian import Circle, JointImage

    kin = ctrl.kinematics
    if isinstance(plant, TwoLinkArm):
        # From rest (the arm starts at rest) and about an elbow bent 1 rad: at q2 = 0,
        # stretched out, no joint velocity gives the tip a velocity along the arm.
        pose = np.array(_TWO_LINK_TASK_POSE)
        swing = np.array([0.0, 1.0, -1.0, 1.0, -1.0, 0.0])[:, None] * 0.2
        joint = QuinticViaPoints(np.arange(6) * 2.0, pose + swing)
        q0 = pose
        traj = JointImage(joint, kin)
    else:
        q0 = np.asarray(getattr(plant, "home", np.zeros(ctrl.n)), dtype=float)
        u, w = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
        r = _CIRCLE["radius"]
        traj = Circle(kin.position(q0) - r * u, r, _CIRCLE["frequency"],
                      max(float(t_grid[-1]), 1e-3), u=u, w=w, ramp=_CIRCLE["ramp"])
    x_d, dx_d, ddx_d = traj.sample(t_grid)
    return q0, np.ascontiguousarray(np.stack([x_d, dx_d, ddx_d], axis=1))


def _controller_for(controller, n, dt, plant):
    from .export_c import EXPORTABLE

    if isinstance(controller, Controller):
        return _check_object(controller, n, dt)
    name = v.check_choice(_OWN, "controller", controller, EXPORTABLE)
    takes = registry.parameters(name)
    params = {"dt": dt, "L": dt} if "L" in takes else {"dt": dt}  # PID has no TDE
    if "M_bar" in takes and not isinstance(plant, TwoLinkArm):
        params["M_bar"] = _suggested_M_bar(plant)
    return registry.build(name, n, **params)


class _Realtime:
    """SCHED_FIFO and mlockall where permitted, undone on exit; ``notes`` say what was not."""

    def __init__(self, enable: bool):
        self.enable = enable
        self.fifo = False
        self.mlock = False
        self.notes = []
        self._old_policy = None
        self._libc = None

    def __enter__(self):
        if not self.enable:
            return self
        if hasattr(os, "sched_setscheduler"):
            try:
                self._old_policy = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(_FIFO_PRIORITY))
                self.fifo = True
            except OSError as exc:
                self.notes.append(f"SCHED_FIFO not permitted ({exc.strerror}); ran with the "
                                  "default policy")
        else:
            self.notes.append("SCHED_FIFO not available on this platform")
        name = ctypes.util.find_library("c")
        try:
            self._libc = ctypes.CDLL(name, use_errno=True)
            if self._libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
                self.mlock = True
            else:
                self.notes.append(f"mlockall not permitted "
                                  f"({os.strerror(ctypes.get_errno())}); memory not locked")
        except (OSError, AttributeError, TypeError):
            self.notes.append("mlockall not available on this platform")
        return self

    def __exit__(self, *exc):
        if self.mlock:
            self._libc.munlockall()
        if self.fifo:
            policy, param = self._old_policy
            os.sched_setscheduler(0, policy, param)
        return False


def _stepper(plant, substeps):
    """``advance(t, tau, dt) -> (q, dq)`` of the plant: the two-link arm's compiled RK4 sample
    (the simulator's own), or the engine's step."""
    if isinstance(plant, TwoLinkArm):
        from ..plants import kernels as PK
        from ..simulation import rk4_sample_two_link

        _kind, p = plant.kernel()
        q, dq, ddq0 = np.zeros(2), np.zeros(2), np.zeros(2)
        empty = np.zeros((0, 2))
        none = (empty, empty, empty, np.zeros(0), empty, empty)

        def reset(q0):
            q[:] = q0
            dq[:] = 0.0

        def advance(t, tau, dt):
            _ok, ddq0[0], ddq0[1] = PK.two_link_accel(p, t, q[0], q[1], dq[0], dq[1], tau[0],
                                                      tau[1], 0.0, 0.0)
            rk4_sample_two_link(p, t, dt / substeps, substeps, q, dq, tau, ddq0, 0, *none)
            return q, dq

        return reset, advance

    def reset(q0):
        plant.reset(q0, np.zeros(plant.n))

    def advance(t, tau, dt):
        q, dq = plant.advance(t, tau, dt, substeps, None)
        return np.asarray(q, dtype=float), np.asarray(dq, dtype=float)

    return reset, advance


def check_samples(duration: float, rate: float) -> int:
    """The samples of a run of ``duration`` seconds at ``rate`` Hz, 2 to :data:`MAX_SAMPLES`
    (a ParameterError naming ``duration`` otherwise)."""
    samples = round(duration * rate)
    if samples < 2:
        raise ParameterError(
            f"{_OWN}.duration must give at least 2 samples at rate = {v.fmt(rate)} Hz, got "
            f"{v.fmt(duration)} s", owner=_OWN, name="duration", value=duration)
    if samples > MAX_SAMPLES:
        raise ParameterError(
            f"{_OWN}.duration must give at most {MAX_SAMPLES} samples at rate = "
            f"{v.fmt(rate)} Hz (duration <= {v.fmt(MAX_SAMPLES / rate)} s), got "
            f"{v.fmt(duration)} s", owner=_OWN, name="duration", value=duration)
    return samples


def _space_and_joints(controller, n, space):
    """The checked ``space`` (None: the space of a controller object, else ``"joint"``) and
    the joints ``n``, taken from a controller object (which must agree with ``space`` and a
    given ``n``)."""
    is_task = isinstance(controller, TaskSpaceController)
    if space is None:
        space = "task" if is_task else "joint"
    space = v.check_choice(_OWN, "space", space, SPACES)
    if isinstance(controller, Controller) and is_task != (space == "task"):
        v.reject(_OWN, "space", f"be {'task' if is_task else 'joint'!r} (or None) for the "
                 f"{'task' if is_task else 'joint'}-space controller {controller.name!r}",
                 space)
    if isinstance(controller, Controller):
        if n is not None and n != controller.n:
            raise ParameterError(
                f"{_OWN}.n = {n} does not match the controller's {controller.n} joints",
                owner=_OWN, name="n", value=n)
        n = controller.n
    return space, n


def _controller_and_reference(controller, n, dt, plant, label, task, t_grid):
    """The controller of the run, its start pose [rad] and its reference ``(samples, 3, m)``
    (position, velocity, acceleration at each time of ``t_grid`` [s]): the task-space
    controller and Cartesian path of :func:`_task_reference`, or the joint-space controller
    and the sinusoid of :func:`_joint_trajectory`."""
    if task:
        ctrl = _task_controller_for(controller, n, dt, plant, label)
        q_start, ref = _task_reference(ctrl, plant, t_grid)
        return ctrl, q_start, ref
    ctrl = _controller_for(controller, n, dt, plant)
    q_d, dq_d, ddq_d = _joint_trajectory(plant, n).sample(t_grid)
    ref = np.ascontiguousarray(np.stack([q_d, dq_d, ddq_d], axis=1))
    return ctrl, q_d[0], ref


def _warm_up(ctrl, reset, advance, q_start, ref0, dt) -> np.ndarray:
    """One untimed sample from ``q_start``, then controller and plant reset to it again (the
    first calls compile or load the kernels, which must not count as a late sample); returns
    the position [rad] the timed loop starts from."""
    reset(q_start)
    ctrl.reset(q_start)
    advance(0.0, ctrl.step(0.0, q_start.copy(), None, ref0).copy(), dt)
    reset(q_start)
    q = q_start.copy()
    ctrl.reset(q)
    return q


@dataclass
class _LoopRun:
    """What :func:`_timed_loop` measured, per sample (the first ``done`` are valid): the
    wake-up time, step latency, cycle and lateness past the deadline [ns], the end
    effector's position the controller measured [m] (task space, else empty), the deadline
    misses and the run's status."""

    wake: np.ndarray
    step: np.ndarray
    cycle: np.ndarray
    late: np.ndarray
    x_meas: np.ndarray
    missed: int
    status: str
    done: int


def _timed_loop(ctrl, advance, q, ref, dt, period_ns, task) -> _LoopRun:
    """Run ``ctrl`` on the deadlines ``t0 + k period_ns`` [ns] from ``q`` (module notes):
    sleep to :data:`SPIN_WINDOW` before each, spin the rest, step the controller and the
    plant; stop early where the plant's state becomes non-finite."""
    samples = len(ref)
    spin_ns = round(SPIN_WINDOW * 1e9)
    wake = np.zeros(samples, dtype=np.int64)
    step = np.zeros(samples, dtype=np.int64)
    cycle = np.zeros(samples, dtype=np.int64)
    late = np.zeros(samples, dtype=np.int64)
    # The end effector's position at each sample (task space), as the controller measured it.
    x_meas = np.full((samples if task else 0, 3), np.nan)
    missed = 0
    status = "ok"
    done = samples
    clock = time.perf_counter_ns
    start = clock() + period_ns
    for k in range(samples):
        deadline = start + k * period_ns
        remaining = deadline - clock()
        if remaining > spin_ns:
            time.sleep((remaining - spin_ns) * 1e-9)
        while clock() < deadline:
            pass
        woke = clock()
        tau = ctrl.step(k * dt, q, None, ref[k])
        ready = clock()
        q, dq = advance(k * dt, tau, dt)
        finished = clock()
        wake[k], late[k] = woke, woke - deadline
        step[k], cycle[k] = ready - woke, finished - woke
        if ready - deadline > period_ns:
            missed += 1
        if task:
            x_meas[k] = ctrl.x
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            status = f"stopped at sample {k + 1}: the plant state became non-finite"
            done = k + 1
            break
    return _LoopRun(wake=wake, step=step, cycle=cycle, late=late, x_meas=x_meas,
                    missed=missed, status=status, done=done)


def _task_error(ctrl, ref, x_meas):
    """The task error ``|x_d - x(q)|`` [m] of each sample, on the controller's task axes."""
    axes = list(ctrl.task_axes)
    diff = ref[:, 0, :][:, axes] - x_meas[:, axes]
    return np.sqrt(np.sum(diff ** 2, axis=1))


def rt_check(controller="antsm", *, n: int | None = None, rate: float = 1000.0,
             duration: float = 1.0, plant=None, substeps: int = 1,
             realtime: bool = False, space: str | None = None) -> RtCheckResult:
    """Run ``controller`` at ``rate`` Hz against ``plant`` for ``duration`` seconds and time it.

    Args:
        controller: a name (``"tdc"``, ``"ntsm"``, ``"cntsm"``, ``"antsm"``: the class's
            default gains, ``dt = L = 1 / rate``; on a robot of the catalogue ``M_bar`` from
            :func:`~tdcontrol.analysis.suggest_M_bar` near the start pose; with
            ``space="task"`` their task-space forms, :data:`TASK_CONTROLLERS`, on the plant's
            kinematics) or a :class:`~tdcontrol.controllers.Controller` with
            ``dt = 1 / rate`` (a :class:`~tdcontrol.controllers.task_space.TaskSpaceController`
            runs in task space).
        n: joints: None (those of ``plant`` or of the controller object; the two-link arm
            when neither says), or the plant chosen by default (2: the two-link arm; 6: ur5;
            7: panda); given with a plant or a controller object, it must match theirs.
        rate: loop rate [Hz], in (0, 100000].
        duration: [s], > 0; ``round(duration * rate)`` samples, 2 to :data:`MAX_SAMPLES`.
        plant: None (by ``n``), ``"two-link"``, a robot name of :mod:`tdcontrol.plants.robots`, or a
            :class:`~tdcontrol.Plant` object.
        substeps: integration steps of the plant per sample (>= 1).
        realtime: try ``SCHED_FIFO`` (priority 80) and ``mlockall`` for the run.
        space: ``"joint"`` or ``"task"`` (:data:`SPACES`); None: ``"task"`` for a task-space
            controller object, else ``"joint"``. In task space the reference is Cartesian
            (module docstring) and the result has ``task_error_m`` and ``compiled_step``.

    Returns:
        An :class:`RtCheckResult`; its ``summary()`` is the ``--json`` document of
        ``tdcontrol rt-check``.
    """
    rate = v.check_number(_OWN, "rate", rate, lo=0.0, hi=1e5, lo_open=True)
    duration = v.check_number(_OWN, "duration", duration, lo=0.0, lo_open=True)
    samples = check_samples(duration, rate)
    if n is not None:
        n = v.check_joints(_OWN, n)
    substeps = v.check_substeps(_OWN, substeps)
    realtime = v.check_bool(_OWN, "realtime", realtime)
    space, n = _space_and_joints(controller, n, space)
    plant_obj, plant_label = _pick_plant(plant, n)
    n = plant_obj.n
    dt = 1.0 / rate
    task = space == "task"
    ctrl, q_start, ref = _controller_and_reference(controller, n, dt, plant_obj, plant_label,
                                                   task, np.arange(samples) * dt)
    reset, advance = _stepper(plant_obj, substeps)
    q = _warm_up(ctrl, reset, advance, q_start, ref[0], dt)
    with _Realtime(realtime) as rt:
        run = _timed_loop(ctrl, advance, q, ref, dt, round(1e9 / rate), task)
    done = run.done
    task_error = compiled = None
    if task:
        task_error = _task_error(ctrl, ref[:done], run.x_meas[:done])
        compiled = bool(ctrl.compiled_step)
    return RtCheckResult(
        controller=ctrl.name, plant=plant_label, n=n, rate=rate, samples=done,
        period_us=np.diff(run.wake[:done]) / 1e3, step_us=run.step[:done] / 1e3,
        cycle_us=run.cycle[:done] / 1e3, late_us=run.late[:done] / 1e3, missed=run.missed,
        sched_fifo=rt.fifo, mlock=rt.mlock, notes=tuple(rt.notes), status=run.status,
        space=space, task_error_m=task_error, compiled_step=compiled)

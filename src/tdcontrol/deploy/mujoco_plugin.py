"""A MuJoCo actuator plugin around a controller exported by :func:`~tdcontrol.deploy.export_c`.

:func:`export_mujoco_plugin` writes what :func:`export_c` writes and, beside it,
``tdc_NAME_mujoco.c``: an actuator plugin for MuJoCo's plugin API (``mjplugin.h``) that runs
the exported controller inside ``mj_step``, and ``build_mujoco_plugin.sh``, which compiles both
into ``libtdc_NAME_mujoco.so`` against the headers and the ``libmujoco.so.*`` of the installed
``mujoco`` Python package (:func:`build_plugin` does the same from Python). Nothing is
downloaded.

How the plugin runs (the generated README says it to the user of the files):

* **Registration.** Loading the library (``mujoco.mj_loadPluginLibrary``) registers one
  actuator plugin, ``"tdcontrol.tdc_NAME"`` unless named otherwise, from a constructor
  (``mjPLUGIN_LIB_INIT``). MuJoCo keeps one plugin of a name per process.
* **Actuators.** One plugin instance drives ``N`` actuators, those that name it, in the order
  of the model's actuators: that is the controller's joint order. Each must drive a hinge or
  slide joint with ``gear="1"``, so that the force written into ``actuator_force`` is the
  joint torque [N m] bit for bit; a ``forcerange`` clamps it as tdcontrol's plant clamps to its
  torque limit.
* **Sampling.** The controller samples every ``dt`` [s] (the exported ``TDC_NAME_DT``), which
  must be a whole number ``S`` of the model's ``timestep``. A sample becomes due at the reset
  and after every ``S``-th model step (the plugin's ``advance`` callback, one per ``mj_step``);
  the first evaluation of the actuator forces after that (the ``mj_forward`` that starts the
  next ``mj_step``) takes it from ``qpos`` (and ``qvel``) as they are then, and the torque is
  held through the ``S`` steps, the intermediate stages of RK4 included. That is tdcontrol's
  own loop (:mod:`tdcontrol.simulation.mujoco_loop`): sample ``k`` is the state after ``k S``
  engine steps, its torque is applied through the next ``S``. A second evaluation at the same
  ``d->time`` before the model steps (``mj_forward`` after setting the initial state, then
  ``mj_step``) takes the sample again from the state it sees then, from the controller as it
  was before it: the state the step integrates from is the one sampled.
* **Reference.** Either the plugin attribute ``q_d`` (a constant set point [rad], one number
  per joint; ``dq_d = ddq_d = 0``) or ``trajectory``, the path of a text table with one row
  per sample, ``t q_d[N] dq_d[N] ddq_d[N]`` (row ``k`` at ``t = k dt``; ``#`` starts a comment
  line); after its last row the last row is repeated. :func:`write_trajectory` writes one from
  any tdcontrol trajectory, with the bits ``simulate`` uses.
* **Velocity.** The attribute ``velocity``: ``"difference"`` (default; backward differences of
  the position, the paper's choice) or ``"measured"`` (the joint velocity ``qvel``).
* **Faults.** A sample the controller refuses (any code but ``OK`` and ``HELD``: a NaN in the
  state, ``HOLD_EXPIRED``) makes the actuators apply zero torque until the next accepted sample
  (after ``HOLD_EXPIRED``, until ``mj_resetData``) and sets the fault flag of the plugin state;
  no torque is ever NaN. The plugin prints nothing while it runs. A configuration error refuses
  the model when it loads: ``mju_warning`` says what is wrong, and the ``ValueError`` that
  ``mujoco.MjModel`` raises (``plugin->init failed``) carries that message.
* **State.** Everything the plugin remembers lives in ``d->plugin_state`` (``plugin_stateadr``
  of the instance): a head of readable numbers (:data:`STATE_FIELDS`, :func:`plugin_state`),
  then the controller's state struct as bytes, then a copy of both from before the last sample.
  ``mj_resetData`` restarts the controller (its first sample performs the start-up),
  ``mj_copyData`` and ``mj_getState``/``mj_setState`` with ``mjSTATE_PLUGIN`` carry it.

The plugin computes what :meth:`Controller.step` computes, bit for bit (the C export's
guarantee, built without contraction of multiply-adds); run on the same model, it reproduces
:func:`tdcontrol.simulate` with a :class:`~tdcontrol.plants.mujoco.MujocoPlant` of that model
(tests/deploy/test_mujoco_plugin.py compares the joint trajectories).
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _atomic
from .. import _validate as v
from ..errors import MissingDependency, ParameterError, ParameterTypeError, TdcontrolError
from .export_c import DEFAULT_MAX_HELD, CExport, _c_export, _generate, _write_texts

__all__ = ["export_mujoco_plugin", "MujocoPluginExport", "build_plugin", "mujoco_paths",
           "write_trajectory", "attach_plugin", "plugin_state", "STATE_FIELDS",
           "PluginBuildError", "BUILD_FLAGS", "VELOCITIES"]

_OWN = "export_mujoco_plugin"

#: Compiler flags of the plugin library. ``-std=c11``: MuJoCo's headers use anonymous unions
#: (the controller is C99 and keeps its bits under C11); ``-ffp-contract=off``: no fused
#: multiply-adds, the simulator's roundings; ``-fvisibility=hidden``: the controller's
#: functions stay private to the library, so that two plugins exported from controllers of the
#: same name (and so with the same ``tdc_NAME_step`` symbol) loaded into one process each call
#: their own.
BUILD_FLAGS = ("-std=c11", "-O2", "-ffp-contract=off", "-fPIC", "-shared", "-fvisibility=hidden",
               "-Wall", "-Wextra", "-Werror")

#: The values of the plugin attribute ``velocity``.
VELOCITIES = ("difference", "measured")

#: The readable head of an instance's ``plugin_state``, by index: what each number is.
STATE_FIELDS = (
    ("slot", "index k of the current sample slot (t = k dt after the reset; the reference row)"),
    ("samples", "samples taken since the reset"),
    ("code", "return code of the last tdc_NAME_step (-1: none yet; 0 OK, 2 HELD, ...)"),
    ("fault", "1 while the last sample was refused and the torque is zero, else 0"),
    ("faults", "samples refused since the reset"),
    ("steps", "model steps since the current slot began"),
    ("due", "1: the next evaluation of the actuator forces takes a sample"),
    ("time", "d->time of the last sample [s] (NaN before the first)"),
)
_S = {name: i for i, (name, _what) in enumerate(STATE_FIELDS)}
#: Index of the held torque [N m] (N numbers) in the head.
_S_TAU = len(STATE_FIELDS)

# A plugin name MuJoCo and a C string literal take as they are; MuJoCo compares names without
# regard to case.
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_.\-]{0,99}")


class PluginBuildError(TdcontrolError, RuntimeError):
    """The C compiler refused the plugin; the message ends with its output."""


@dataclass(frozen=True)
class MujocoPluginExport:
    """What :func:`export_mujoco_plugin` wrote.

    Attributes:
        c: the :class:`~tdcontrol.deploy.export_c.CExport` of the controller's files.
        source: ``tdc_NAME_mujoco.c``, the plugin.
        script: ``build_mujoco_plugin.sh``, which builds :attr:`library`.
        library: the path the build writes, ``libtdc_NAME_mujoco.so`` (not built yet).
        name: the plugin's name in the MJCF (``<plugin plugin="...">``).
        n: joints (actuators per instance). dt: the controller's sample period [s].
    """

    c: CExport
    source: Path
    script: Path
    library: Path
    name: str
    n: int
    dt: float

    def build_command(self, python: str | None = None) -> str:
        """The shell command that builds the library, the ``mujoco`` package found by
        ``python`` (default: the interpreter running this)."""
        return (f"PYTHON={shlex.quote(python or sys.executable)} sh "
                f"{shlex.quote(_shell_path(self.script))}")


def _shell_path(p) -> str:
    """``p`` as a POSIX shell reads it as a file, not an option."""
    text = str(p)
    return text if not text.startswith("-") else f"./{text}"


def export_mujoco_plugin(controller, out_dir, *, n: int | None = None, dt: float | None = None,
                         params: dict | None = None, unlimited: bool = False,
                         max_held: int = DEFAULT_MAX_HELD,
                         plugin_name: str | None = None) -> MujocoPluginExport:
    """Write :func:`export_c`'s files, the MuJoCo actuator plugin ``tdc_NAME_mujoco.c`` and
    ``build_mujoco_plugin.sh`` into ``out_dir`` (the README gains a section on the plugin).

    Everything is validated and generated first; the six files are then written together, each
    atomically: all of them, or none on an error.

    Args:
        controller, out_dir, n, dt, params, unlimited, max_held: as :func:`export_c`.
        plugin_name: the plugin's registered name, letters, digits, ``_``, ``.`` and ``-``
            (default ``"tdcontrol.tdc_NAME"``). MuJoCo keeps one plugin of a name per process
            (names compared without case): give two plugins loaded together different names.

    Returns:
        A :class:`MujocoPluginExport`.

    Raises:
        ParameterError, ParameterTypeError: what :func:`export_c` raises, and a
            ``plugin_name`` that is not such a name.
    """
    if plugin_name is not None:
        if not isinstance(plugin_name, str):
            raise ParameterTypeError(
                f"{_OWN}.plugin_name must be a str or None, got {v.fmt(plugin_name)}",
                owner=_OWN, name="plugin_name", value=plugin_name)
        if not _NAME.fullmatch(plugin_name):
            v.reject(_OWN, "plugin_name", "start with a letter and hold only letters, digits, "
                     "'_', '.' and '-' (at most 100 characters)", plugin_name)
    out, gen, texts = _generate(controller, out_dir, n, dt, params, unlimited, max_held)
    plugin = _PluginGenerator(gen, plugin_name or f"tdcontrol.{gen.prefix}")
    texts[plugin.source_name] = plugin.source()
    texts["build_mujoco_plugin.sh"] = plugin.script()
    texts["README.md"] += plugin.readme()
    paths = _write_texts(out, texts)
    script = out / "build_mujoco_plugin.sh"
    # The script runs as "sh build_mujoco_plugin.sh" too; executable is a convenience.
    with contextlib.suppress(OSError):
        script.chmod(0o755)
    return MujocoPluginExport(c=_c_export(gen, paths, texts), source=out / plugin.source_name,
                              script=script, library=out / plugin.library_name,
                              name=plugin.name, n=gen.n, dt=float(gen.ctrl.dt))


# -- finding MuJoCo and building ------------------------------------------------------------------

def mujoco_paths() -> tuple[Path, Path]:
    """``(include folder, libmujoco)`` of the installed ``mujoco`` Python package, found from
    ``mujoco.__file__``.

    Raises:
        MissingDependency: ``mujoco`` is not installed, or its wheel has no headers or no
            shared library.
    """
    from ..plants.mujoco import INSTALL_HINT, import_mujoco

    folder = Path(import_mujoco().__file__).resolve().parent
    include = folder / "include"
    libs = sorted(folder.glob("libmujoco.so.*")) or sorted(folder.glob("libmujoco.*.dylib"))
    if not (include / "mujoco" / "mjplugin.h").is_file() or not libs:
        raise MissingDependency(
            f"the installed mujoco package ({folder}) has no include/mujoco/mjplugin.h or no "
            f"libmujoco shared library to build a plugin against: {INSTALL_HINT}")
    return include, libs[-1]


def _compiler(cc) -> list:
    """The compiler's command words: ``cc`` (a program), else ``$CC`` (which may carry flags,
    as make's does), else the first of cc, gcc and clang on PATH."""
    if cc is not None:
        if isinstance(cc, bytes) or not isinstance(cc, str | os.PathLike):
            raise ParameterTypeError(f"build_plugin.cc must be a program name or path or None, "
                                     f"got {v.fmt(cc)}", owner="build_plugin", name="cc",
                                     value=cc)
        return [str(cc)]
    if os.environ.get("CC", "").strip():
        return shlex.split(os.environ["CC"])
    found = next((c for c in ("cc", "gcc", "clang") if shutil.which(c)), None)
    if found is None:
        raise MissingDependency("build_plugin needs a C compiler (cc, gcc or clang on PATH, or "
                                "the CC environment variable)")
    return [found]


def build_plugin(out_dir, *, cc=None) -> Path:
    """Compile the plugin written into ``out_dir`` by :func:`export_mujoco_plugin` into
    ``out_dir/libtdc_NAME_mujoco.so``, against the installed ``mujoco`` package
    (:func:`mujoco_paths`), with :data:`BUILD_FLAGS`; what ``build_mujoco_plugin.sh`` does.

    Args:
        out_dir: the export's folder, or the :class:`MujocoPluginExport`.
        cc: the C compiler (default: ``$CC``, else ``cc``, ``gcc`` or ``clang``).

    Returns:
        The library's path, for ``mujoco.mj_loadPluginLibrary``. A library loaded into a
        process stays loaded: load a rebuilt one under a new path (and a new plugin name).

    Raises:
        ParameterError: ``out_dir`` holds no plugin (or more than one).
        MissingDependency: no mujoco or no C compiler.
        PluginBuildError: the compiler failed (its output in the message).
    """
    own = "build_plugin"
    folder = out_dir.source.parent if isinstance(out_dir, MujocoPluginExport) else out_dir
    if isinstance(folder, bytes) or not isinstance(folder, str | os.PathLike):
        raise ParameterTypeError(f"{own}.out_dir must be a folder or a MujocoPluginExport, got "
                                 f"{v.fmt(out_dir)}", owner=own, name="out_dir", value=out_dir)
    folder = Path(folder)
    sources = sorted(folder.glob("tdc_*_mujoco.c")) if folder.is_dir() else []
    if len(sources) != 1:
        v.reject(own, "out_dir", "be a folder written by export_mujoco_plugin (one "
                 f"tdc_NAME_mujoco.c; found {len(sources)})", str(folder))
    prefix = sources[0].name[:-len("_mujoco.c")]
    controller = folder / f"{prefix}.c"
    if not controller.is_file():
        v.reject(own, "out_dir", f"hold {prefix}.c beside {sources[0].name}", str(folder))
    include, lib = mujoco_paths()
    library = folder / f"lib{prefix}_mujoco.so"
    cmd = [*_compiler(cc), *BUILD_FLAGS, f"-I{include}", str(controller), str(sources[0]),
           str(lib), f"-Wl,-rpath,{lib.parent}", "-lm", "-o", str(library)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise MissingDependency(f"build_plugin: cannot run the C compiler {cmd[0]!r}: {exc}") \
            from None
    if done.returncode != 0:
        raise PluginBuildError(f"build_plugin: {shlex.join(cmd)} exited {done.returncode}:\n"
                               f"{(done.stderr or done.stdout).strip()[-4000:]}")
    return library


# -- the reference table and the model --------------------------------------------------------

def write_trajectory(path, trajectory, *, duration: float, dt: float) -> Path:
    """Write the plugin's ``trajectory`` table of ``trajectory`` sampled every ``dt`` from 0 to
    ``duration``: one row ``t q_d[n] dq_d[n] ddq_d[n]`` per sample [s, rad, rad/s, rad/s^2],
    the samples :func:`tdcontrol.simulate` hands the controller (the same bits; every number
    written so that it reads back exactly). Written atomically.

    Args:
        path: the file to write.
        trajectory: any :class:`~tdcontrol.trajectories.Trajectory` covering ``[0, duration]``.
        duration: [s], a whole number of ``dt``. dt: the controller's sample period [s].

    Returns:
        ``path`` as a Path.
    """
    from ..trajectories import Trajectory, sample_grid

    own = "write_trajectory"
    if not isinstance(trajectory, Trajectory):
        raise ParameterTypeError(f"{own}.trajectory must be a Trajectory, got "
                                 f"{type(trajectory).__name__}", owner=own, name="trajectory",
                                 value=trajectory)
    if isinstance(path, bytes) or not isinstance(path, str | os.PathLike) or str(path) == "":
        raise ParameterTypeError(f"{own}.path must be a file name (str or path), got "
                                 f"{v.fmt(path)}", owner=own, name="path", value=path)
    dt = v.check_number(own, "dt", dt, lo=0.0, lo_open=True)
    steps = v.check_sample_count(own, duration, dt)
    if not trajectory.covers(duration):
        v.reject(own, "duration", f"lie within the trajectory (it ends at "
                 f"{v.fmt(trajectory.duration)} s)", duration)
    v.check_memory(own, "duration", duration, 8.0 * (3 * trajectory.n + 1) * (steps + 1) * 4,
                   f"{steps + 1} rows", "shorten duration or raise dt")
    grid = sample_grid(trajectory, steps, dt)
    n = trajectory.n
    head = (f"# t q_d[{n}] dq_d[{n}] ddq_d[{n}]: the reference every dt = {dt!r} s "
            "(tdcontrol.deploy.write_trajectory)\n")
    table = np.hstack([grid.t[:, None], grid.q_d, grid.dq_d, grid.ddq_d])
    body = "".join(" ".join(repr(float(x)) for x in row) + "\n" for row in table)
    return _atomic.write_text(path, head + body)


def attach_plugin(mjcf: str, plugin_name: str, joints, *, q_d=None, trajectory=None,
                  velocity: str | None = None, tau_max=None, instance: str = "tdcontrol") -> str:
    """``mjcf`` with one instance of the plugin driving ``joints``: an ``<extension>`` entry
    declaring the instance with its attributes, and one ``<actuator><plugin>`` per joint (in
    the controller's joint order), ``gear="1"``, ``forcerange`` from ``tau_max``.

    Args:
        mjcf: an MJCF document (text).
        plugin_name: the plugin's name (:attr:`MujocoPluginExport.name`).
        joints: the joint names, one per joint of the controller.
        q_d: a constant set point [rad], one per joint; or
        trajectory: the path of a table written by :func:`write_trajectory` (absolute, or
            relative to the working directory of the process that loads the model).
        velocity: ``"difference"`` or ``"measured"`` (default: the plugin's, difference).
        tau_max: a torque limit [N m], scalar or one per joint, as the actuators'
            ``forcerange``; None: unlimited actuators (the controller's own limit stays).
        instance: the instance's name.

    Returns:
        The MJCF text.
    """
    own = "attach_plugin"
    if not isinstance(mjcf, str):
        raise ParameterTypeError(f"{own}.mjcf must be MJCF text, got {v.fmt(mjcf)}",
                                 owner=own, name="mjcf", value=mjcf)
    try:
        root = ET.fromstring(mjcf)
    except ET.ParseError as exc:
        raise ParameterError(f"{own}.mjcf is not well-formed XML ({exc})", owner=own,
                             name="mjcf") from None
    if root.tag != "mujoco":
        v.reject(own, "mjcf", "have a <mujoco> root", f"<{root.tag}>")
    if not isinstance(plugin_name, str) or not _NAME.fullmatch(plugin_name):
        v.reject(own, "plugin_name", "be a plugin name (letters, digits, '_', '.', '-')",
                 plugin_name, ParameterTypeError if not isinstance(plugin_name, str)
                 else ParameterError)
    try:
        names = None if isinstance(joints, str) else list(joints)
    except TypeError:
        names = None
    if names is None or not all(isinstance(j, str) for j in names):
        raise ParameterTypeError(f"{own}.joints must be a sequence of joint names, got "
                                 f"{v.fmt(joints)}", owner=own, name="joints", value=joints)
    joints = names
    n = len(joints)
    if n == 0 or len(set(joints)) != n:
        v.reject(own, "joints", "name one or more distinct joints", joints)
    if (q_d is None) == (trajectory is None):
        raise ParameterError(f"{own}: give exactly one of q_d (a set point) and trajectory "
                             f"(a table file), got q_d = {v.fmt(q_d)} and trajectory = "
                             f"{v.fmt(trajectory)}", owner=own, name="q_d", value=q_d)
    config = {}
    if q_d is not None:
        config["q_d"] = " ".join(repr(float(x)) for x in v.check_array(own, "q_d", q_d, (n,)))
    else:
        if isinstance(trajectory, bytes) or not isinstance(trajectory, str | os.PathLike):
            raise ParameterTypeError(f"{own}.trajectory must be a file name, got "
                                     f"{v.fmt(trajectory)}", owner=own, name="trajectory",
                                     value=trajectory)
        config["trajectory"] = str(trajectory)
    if velocity is not None:
        config["velocity"] = v.check_choice(own, "velocity", velocity, VELOCITIES)
    limit = None if tau_max is None else v.check_per_joint(own, "tau_max", tau_max, n, lo=0.0,
                                                           lo_open=True)
    if not isinstance(instance, str) or not instance:
        v.reject(own, "instance", "be a non-empty name", instance, ParameterTypeError)
    extension = root.find("extension")
    if extension is None:
        extension = ET.SubElement(root, "extension")
    declared = ET.SubElement(extension, "plugin", plugin=plugin_name)
    inst = ET.SubElement(declared, "instance", name=instance)
    for key, value in config.items():
        ET.SubElement(inst, "config", key=key, value=value)
    actuators = root.find("actuator")
    if actuators is None:
        actuators = ET.SubElement(root, "actuator")
    for i, joint in enumerate(joints):
        attrs = {"joint": joint, "instance": instance, "gear": "1"}
        if limit is not None:
            attrs.update(forcelimited="true",
                         forcerange=f"{-float(limit[i])!r} {float(limit[i])!r}")
        ET.SubElement(actuators, "plugin", attrs)
    return ET.tostring(root, encoding="unicode")


def plugin_state(model, data, instance=0) -> dict:
    """The readable head of a plugin instance's state (:data:`STATE_FIELDS`) and the torque it
    holds [N m]: ``{"slot": int, "samples": int, "code": int, "fault": bool, "faults": int,
    "steps": int, "due": bool, "time": float, "tau": ndarray}``.

    Args:
        model, data: the ``mujoco.MjModel`` and ``mujoco.MjData``.
        instance: the instance's index among the model's plugin instances, or its name.
    """
    own = "plugin_state"
    if isinstance(instance, str):
        from ..plants.mujoco import import_mujoco

        mj = import_mujoco()
        index = mj.mj_name2id(model, mj.mjtObj.mjOBJ_PLUGIN, instance)
        if index < 0:
            v.reject(own, "instance", "name a plugin instance of the model", instance)
        instance = index
    instance = v.check_int(own, "instance", instance, lo=0, hi=int(model.nplugin) - 1)
    n = int(np.count_nonzero(np.asarray(model.actuator_plugin) == instance))
    adr = int(model.plugin_stateadr[instance])
    head = np.array(data.plugin_state[adr:adr + _S_TAU + n])
    out = {name: head[i] for name, i in _S.items()}
    for key in ("slot", "samples", "code", "faults", "steps"):
        out[key] = int(out[key])
    out["fault"] = bool(out["fault"])
    out["due"] = bool(out["due"])
    out["time"] = float(out["time"])
    out["tau"] = head[_S_TAU:].copy()
    return out


# -- the generated texts ------------------------------------------------------------------------

# The C text of the plugin that does not depend on the controller, in the order of the
# source; the parts that do are the methods of _PluginGenerator that emit them.

#: Blank-separated numbers of a text (an attribute, a line of the trajectory table).
_C_PARSE_NUMBERS = """
static int is_space(char c)
{
    return c == ' ' || c == '\\t' || c == '\\r' || c == '\\n' || c == '\\v' || c == '\\f';
}

/* Exactly count finite numbers separated by blanks, from text into x: 1, or 0 if not. */
static int parse_numbers(const char *text, double *x, int count)
{
    const char *s = text;
    char *end;
    int i;
    for (i = 0; i < count; ++i) {
        x[i] = strtod(s, &end);
        if (end == s || !isfinite(x[i])) return 0;
        s = end;
    }
    while (is_space(*s)) ++s;
    return *s == '\\0';
}
"""

#: The actuators of an instance: those that name it, each checked (joint, hinge or slide,
#: gear 1, no joint twice).
_C_FIND_ACTUATORS = """
static const char *actuator_name(const mjModel *m, int a)
{
    const char *name = mj_id2name(m, mjOBJ_ACTUATOR, a);
    return name != NULL && name[0] != '\\0' ? name : "(unnamed)";
}

/* This instance's actuators: N of them, each on its own hinge or slide joint, gear 1 (the
 * force written is then the joint torque, bit for bit). */
static int find_actuators(const mjModel *m, int instance, config *cfg)
{
    int a, j, k, count = 0;
    for (a = 0; a < (int)m->nactuator; ++a) {
        if (m->actuator_plugin[a] != instance) continue;
        if (count == N) {
            ++count;
            continue;
        }
        if (m->actuator_trntype[a] != mjTRN_JOINT) {
            mju_warning(WHO "actuator %d %s must drive a joint (joint=\\"...\\")", a,
                        actuator_name(m, a));
            return 0;
        }
        j = m->actuator_trnid[2 * a];
        if (m->jnt_type[j] != mjJNT_HINGE && m->jnt_type[j] != mjJNT_SLIDE) {
            mju_warning(WHO "actuator %d %s: its joint must be a hinge or a slide", a,
                        actuator_name(m, a));
            return 0;
        }
        if (m->actuator_gear[6 * m->actuator_outadr[a]] != 1.0) {
            mju_warning(WHO "actuator %d %s must have gear=\\"1\\" (the controller's output is "
                        "the joint torque), got %g", a, actuator_name(m, a),
                        m->actuator_gear[6 * m->actuator_outadr[a]]);
            return 0;
        }
        for (k = 0; k < count; ++k)
            if (cfg->qpos[k] == m->jnt_qposadr[j]) {
                mju_warning(WHO "actuators %d and %d drive the same joint", cfg->actuator[k], a);
                return 0;
            }
        cfg->actuator[count] = a;
        cfg->qpos[count] = m->jnt_qposadr[j];
        cfg->dof[count] = m->jnt_dofadr[j];
        ++count;
    }
    if (count != N) {
        mju_warning(WHO "instance %d drives %d actuator(s); the controller has %d joint(s) "
                    "(one <actuator><plugin joint=... instance=...> per joint)", instance,
                    count, N);
        return 0;
    }
    return 1;
}
"""

#: The reference of a sample slot: a row of the trajectory table, or the set point at rest.
_C_REFERENCE = """
/* The reference of sample slot k: a row of the table (the last one after its end), or the
 * set point at rest. */
static void reference(const config *cfg, long k, double q_d[N], double dq_d[N],
                      double ddq_d[N])
{
    const double *row;
    int i;
    if (cfg->table != NULL) {
        row = cfg->table + (size_t)(k < cfg->rows ? k : cfg->rows - 1) * 3 * N;
        for (i = 0; i < N; ++i) {
            q_d[i] = row[i];
            dq_d[i] = row[N + i];
            ddq_d[i] = row[2 * N + i];
        }
        return;
    }
    for (i = 0; i < N; ++i) {
        q_d[i] = cfg->q_d[i];
        dq_d[i] = 0.0;
        ddq_d[i] = 0.0;
    }
}
"""

#: MuJoCo's callbacks of the instance (``mjpPlugin``): state size, init and destroy, reset,
#: the actuator forces (compute) and the end of a model step (advance).
_C_CALLBACKS = """
static int plugin_nstate(const mjModel *m, int instance)
{
    (void)m;
    (void)instance;
    return NSTATE;
}

static int plugin_init(const mjModel *m, mjData *d, int instance)
{
    config *cfg = (config *)calloc(1, sizeof *cfg);
    if (cfg == NULL) {
        mju_warning(WHO "out of memory");
        return -1;
    }
    if (!configure(m, instance, cfg)) {
        free(cfg->table);
        free(cfg);
        return -1;
    }
    d->plugin_data[instance] = (uintptr_t)cfg;
    reset_state(d->plugin_state + m->plugin_stateadr[instance]);
    return 0;
}

static void plugin_destroy(mjData *d, int instance)
{
    config *cfg = (config *)d->plugin_data[instance];
    if (cfg != NULL) {
        free(cfg->table);
        free(cfg);
    }
    d->plugin_data[instance] = 0;
}

static void plugin_reset(const mjModel *m, mjtNum *plugin_state, void *plugin_data,
                         int instance)
{
    (void)m;
    (void)plugin_data;
    (void)instance;
    reset_state(plugin_state);
}

/* The actuator forces: a sample when one is due, then the torque held. */
static void plugin_compute(const mjModel *m, mjData *d, int instance, int capability_bit)
{
    const config *cfg = (const config *)d->plugin_data[instance];
    mjtNum *s = d->plugin_state + m->plugin_stateadr[instance];
    int i;
    (void)capability_bit;
    if (cfg == NULL) return; /* the engine zeroed actuator_force */
    if (s[S_DUE] != 0.0) {
        take_sample(d, cfg, s);
    } else if (s[S_STEPS] == 0.0 && d->time == s[S_TIME]) {
        /* Evaluated again at the instant of the last sample before the model stepped (the
         * intermediate stages of RK4 are at later times): the state may have been set since
         * (mj_forward, set qpos, mj_step); take the sample again from the controller as it
         * was, so that the sample is the state the step integrates from. */
        memcpy(s, s + BLOCK, BLOCK * sizeof(mjtNum));
        take_sample(d, cfg, s);
    }
    for (i = 0; i < N; ++i) d->actuator_force[m->actuator_outadr[cfg->actuator[i]]] = s[S_TAU + i];
}

/* One model step done (mj_advance, once per mj_step): after S of them the next sample is
 * due. */
static void plugin_advance(const mjModel *m, mjData *d, int instance)
{
    const config *cfg = (const config *)d->plugin_data[instance];
    mjtNum *s = d->plugin_state + m->plugin_stateadr[instance];
    if (cfg == NULL) return;
    s[S_STEPS] += 1.0;
    if (s[S_STEPS] >= cfg->substeps) {
        s[S_STEPS] = 0.0;
        s[S_SLOT] += 1.0;
        s[S_DUE] = 1.0;
    }
}
"""


class _PluginGenerator:
    """The plugin's C source, its build script and its README section for one exported
    controller (``gen``, the :class:`~tdcontrol.deploy.export_c._Generator`)."""

    def __init__(self, gen, name: str):
        self.gen = gen
        self.name = name
        self.p, self.P = gen.prefix, gen.P
        self.source_name = f"{gen.prefix}_mujoco.c"
        self.library_name = f"lib{gen.prefix}_mujoco.so"

    def source(self) -> str:
        return self._source_head() + self._source_config() + self._source_callbacks()

    def _state_enum(self) -> str:
        rows = []
        for i, (name, what) in enumerate(STATE_FIELDS):
            what = what.replace("tdc_NAME", self.p)
            rows.append(f"    S_{name.upper()}{' = 0' if i == 0 else ''}, /* {what} */")
        rows.append(f"    S_TAU, /* the torque held [N m], {self.P}_N numbers */")
        rows.append(f"    S_HEAD = S_TAU + {self.P}_N /* size of the readable head */")
        return "\n".join(rows)

    def _source_head(self) -> str:
        p, P, gen = self.p, self.P, self.gen
        return f"""\
/* {self.source_name}: the MuJoCo actuator plugin "{self.name}" around {p}:
 * {gen.title()},
 * {gen.n} joint(s), exported by tdcontrol {gen.version}. See README.md.
 *
 * Build against the headers and libmujoco.so.* of the installed mujoco Python package
 * (build_mujoco_plugin.sh does it):
 *     cc {' '.join(BUILD_FLAGS[:5])} \\
 *        {' '.join(BUILD_FLAGS[5:])} -I<mujoco>/include \\
 *        {p}.c {self.source_name} <mujoco>/libmujoco.so.* -Wl,-rpath,<mujoco> -lm \\
 *        -o {self.library_name}
 * and load it with mujoco.mj_loadPluginLibrary("{self.library_name}") before the model.
 *
 * In the model, one instance drives {P}_N actuators, in the controller's joint order:
 *     <extension><plugin plugin="{self.name}"><instance name="tdc">
 *         <config key="q_d" value="..."/>  (or key="trajectory": a table file)
 *     </instance></plugin></extension>
 *     <actuator><plugin joint="..." instance="tdc" forcelimited="true" forcerange="..."/>...
 *
 * Sampling: every {P}_DT s, a whole number S of the model's timestep. A sample is due at the
 * reset and after every S-th model step (advance); the first evaluation of the actuator
 * forces after that (the mj_forward that starts the next mj_step) takes it, and its torque is
 * held through the S steps (RK4 stages included): sample k is the state after k S steps, as
 * in tdcontrol's own MuJoCo loop. A refused sample gives zero torque and sets the fault flag
 * in the plugin state; no torque is NaN. */

/* The finiteness checks of the controller keep a bad sample from the actuators. */
#if defined(__FAST_MATH__) || (defined(__FINITE_MATH_ONLY__) && __FINITE_MATH_ONLY__) \\
    || defined(_M_FP_FAST)
#error "{self.source_name} must not be built with -ffast-math, -Ofast or -ffinite-math-only"
#endif

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "{p}.h"

#define N {P}_N
#define PLUGIN_NAME "{self.name}"
#define WHO PLUGIN_NAME ": "

/* The controller computes in double and its state is stored in mjtNums: a single-precision
 * MuJoCo build would round both (the array size is -1, a compile error, otherwise). */
typedef char {p}_mjtnum_is_double[sizeof(mjtNum) == sizeof(double) ? 1 : -1];

/* The plugin state of an instance, d->plugin_state + m->plugin_stateadr[instance], in
 * mjtNums: a readable head, then the controller's state struct (its bytes), then a copy of
 * both from before the last sample (to take that sample again, see compute). Keeping all of
 * it in plugin_state makes mj_copyData, mj_resetData and mj_getState/mj_setState carry the
 * controller. */
enum {{
{self._state_enum()}
}};
#define CTRL_WORDS ((int)((sizeof({p}_state) + sizeof(mjtNum) - 1) / sizeof(mjtNum)))
#define BLOCK (S_HEAD + CTRL_WORDS)
#define NSTATE (2 * BLOCK)

/* What the model's attributes and actuators fix, read once by init (plugin_data). */
typedef struct {{
    int actuator[N]; /* this instance's actuators, in the controller's joint order */
    int qpos[N]; /* address of each actuator's joint in d->qpos */
    int dof[N]; /* and in d->qvel */
    int substeps; /* model timesteps per controller sample */
    int measured; /* 1: velocity from d->qvel; 0: NULL, backward differences of q */
    double q_d[N]; /* constant set point [rad] (no table) */
    double *table; /* trajectory: q_d, dq_d, ddq_d (3 N numbers) per sample, or NULL */
    long rows; /* samples in the table */
}} config;

static const char *const ATTRIBUTES[] = {{"q_d", "trajectory", "velocity"}};

#define COLUMNS (1 + 3 * N)
#define LINE_CHARS (256 + 64 * COLUMNS)
"""

    def _source_config(self) -> str:
        """The C functions that read an instance's configuration when the model loads: its
        attributes, the trajectory table and its actuators (``configure``)."""
        return _C_PARSE_NUMBERS + self._c_read_table() + _C_FIND_ACTUATORS + self._c_configure()

    def _c_read_table(self) -> str:
        """C ``read_table``: the trajectory file, row ``k`` checked at ``t = k dt``."""
        P = self.P
        return f"""
/* The trajectory table of the file at path into cfg: 1, or 0 with a warning. Row k must be
 * at t = k dt (to a millionth of dt), every number finite. */
static int read_table(const char *path, config *cfg)
{{
    char line[LINE_CHARS + 2];
    double row[COLUMNS], *grown;
    long lineno = 0, capacity = 0;
    size_t len;
    const char *s;
    FILE *fh = fopen(path, "r");
    if (fh == NULL) {{
        mju_warning(WHO "cannot open the trajectory file '%s'", path);
        return 0;
    }}
    while (fgets(line, sizeof line, fh) != NULL) {{
        ++lineno;
        len = strlen(line);
        if (len > 0 && line[len - 1] != '\\n' && !feof(fh)) {{
            mju_warning(WHO "%s, line %ld: longer than %d characters", path, lineno,
                        LINE_CHARS);
            break;
        }}
        for (s = line; is_space(*s); ++s) {{}}
        if (*s == '\\0' || *s == '#') continue;
        if (!parse_numbers(s, row, COLUMNS)) {{
            mju_warning(WHO "%s, line %ld: expected 1 + 3 x %d = %d finite numbers "
                        "(t q_d dq_d ddq_d)", path, lineno, N, COLUMNS);
            break;
        }}
        if (fabs(row[0] - (double)cfg->rows * {P}_DT) > 1e-6 * {P}_DT) {{
            mju_warning(WHO "%s, line %ld: t = %.17g s, expected %.17g s (row %ld, one "
                        "row every dt = %.17g s from 0)", path, lineno, row[0],
                        (double)cfg->rows * {P}_DT, cfg->rows, {P}_DT);
            break;
        }}
        if (cfg->rows == capacity) {{
            capacity = capacity ? 2 * capacity : 1024;
            grown = (double *)realloc(cfg->table, (size_t)capacity * 3 * N * sizeof(double));
            if (grown == NULL) {{
                mju_warning(WHO "%s: out of memory at line %ld", path, lineno);
                break;
            }}
            cfg->table = grown;
        }}
        memcpy(cfg->table + (size_t)cfg->rows * 3 * N, row + 1, 3 * N * sizeof(double));
        cfg->rows += 1;
    }}
    if (!feof(fh) || ferror(fh)) {{
        if (ferror(fh)) mju_warning(WHO "%s: read error after line %ld", path, lineno);
        fclose(fh);
        return 0;
    }}
    fclose(fh);
    if (cfg->rows == 0) {{
        mju_warning(WHO "%s: no rows (t q_d dq_d ddq_d)", path);
        return 0;
    }}
    return 1;
}}
"""

    def _c_configure(self) -> str:
        """C ``configure``: the attributes, the timestep (a whole number of steps per ``dt``)
        and the actuators of an instance."""
        P = self.P
        return f"""
/* Read the attributes and the actuators of the instance into cfg: 1, or 0 with a warning. */
static int configure(const mjModel *m, int instance, config *cfg)
{{
    const char *q_d = mj_getPluginConfig(m, instance, "q_d");
    const char *path = mj_getPluginConfig(m, instance, "trajectory");
    const char *velocity = mj_getPluginConfig(m, instance, "velocity");
    double h = m->opt.timestep, ratio;
    int has_q_d = q_d != NULL && q_d[0] != '\\0', has_path = path != NULL && path[0] != '\\0';

    if (has_q_d == has_path) {{
        mju_warning(WHO "give exactly one of the attributes q_d (a set point, %d numbers "
                    "[rad]) and trajectory (a table file)", N);
        return 0;
    }}
    if (has_q_d && !parse_numbers(q_d, cfg->q_d, N)) {{
        mju_warning(WHO "q_d must be %d finite numbers [rad], got '%s'", N, q_d);
        return 0;
    }}
    if (has_path && !read_table(path, cfg)) return 0;
    if (velocity == NULL || velocity[0] == '\\0' || strcmp(velocity, "difference") == 0) {{
        cfg->measured = 0;
    }} else if (strcmp(velocity, "measured") == 0) {{
        cfg->measured = 1;
    }} else {{
        mju_warning(WHO "velocity must be 'difference' or 'measured', got '%s'", velocity);
        return 0;
    }}
    /* The controller's gains and differences assume its dt: the model must step a whole
     * number of times per sample (the tolerance of tdcontrol's plant). */
    ratio = h > 0.0 ? {P}_DT / h : 0.0;
    cfg->substeps = ratio >= 0.5 && ratio < 1e9 ? (int)floor(ratio + 0.5) : 0;
    if (cfg->substeps < 1 || fabs(cfg->substeps * h - {P}_DT) > 1e-9 * {P}_DT) {{
        mju_warning(WHO "the model's timestep (%.17g s) must divide the controller's dt = "
                    "%.17g s a whole number of times", h, {P}_DT);
        return 0;
    }}
    return find_actuators(m, instance, cfg);
}}
"""

    def _source_callbacks(self) -> str:
        """The C functions that run the controller in ``mj_step`` and the plugin's
        registration."""
        return _C_REFERENCE + self._c_sampling() + _C_CALLBACKS + self._c_registration()

    def _c_sampling(self) -> str:
        """C ``reset_state`` and ``take_sample``: a fresh instance state, and one controller
        sample with its fault handling."""
        p, P = self.p, self.P
        return f"""
/* A fresh instance state: the controller from {p}_init() (its first sample performs the
 * start-up), a sample due, no torque. */
static void reset_state(mjtNum *s)
{{
    {p}_state st;
    int i;
    for (i = 0; i < NSTATE; ++i) s[i] = 0.0;
    memset(&st, 0, sizeof st);
    {p}_init(&st);
    memcpy(s + S_HEAD, &st, sizeof st);
    s[S_CODE] = -1.0;
    s[S_DUE] = 1.0;
    s[S_TIME] = NAN;
    memcpy(s + BLOCK, s, BLOCK * sizeof(mjtNum));
}}

/* One controller sample from the state d holds now. */
static void take_sample(const mjData *d, const config *cfg, mjtNum *s)
{{
    {p}_state st;
    double q[N], dq[N], q_d[N], dq_d[N], ddq_d[N], tau[N];
    int i, code;
    memcpy(s + BLOCK, s, BLOCK * sizeof(mjtNum)); /* as it was, for a sample taken again */
    memcpy(&st, s + S_HEAD, sizeof st);
    for (i = 0; i < N; ++i) {{
        q[i] = d->qpos[cfg->qpos[i]];
        dq[i] = d->qvel[cfg->dof[i]];
    }}
    reference(cfg, (long)s[S_SLOT], q_d, dq_d, ddq_d);
    code = {p}_step(&st, q, cfg->measured ? dq : NULL, q_d, dq_d, ddq_d, tau);
    if (code == {P}_OK || code == {P}_HELD) {{
        for (i = 0; i < N; ++i) s[S_TAU + i] = tau[i];
        s[S_FAULT] = 0.0;
    }} else {{
        /* Refused: no torque was written and the controller is unchanged. Apply none rather
         * than the last one, which the controller no longer stands behind (HOLD_EXPIRED). */
        for (i = 0; i < N; ++i) s[S_TAU + i] = 0.0;
        s[S_FAULT] = 1.0;
        s[S_FAULTS] += 1.0;
    }}
    memcpy(s + S_HEAD, &st, sizeof st);
    s[S_CODE] = (mjtNum)code;
    s[S_SAMPLES] += 1.0;
    s[S_DUE] = 0.0;
    s[S_TIME] = d->time;
}}
"""

    def _c_registration(self) -> str:
        """C ``mjPLUGIN_LIB_INIT``: registers the actuator plugin when the library loads."""
        p = self.p
        return f"""
mjPLUGIN_LIB_INIT({p}_mujoco)
{{
    mjpPlugin plugin;
    mjp_defaultPlugin(&plugin);
    plugin.name = PLUGIN_NAME;
    plugin.capabilityflags |= mjPLUGIN_ACTUATOR;
    plugin.nattribute = (int)(sizeof ATTRIBUTES / sizeof ATTRIBUTES[0]);
    plugin.attributes = ATTRIBUTES;
    plugin.nstate = plugin_nstate;
    plugin.init = plugin_init;
    plugin.destroy = plugin_destroy;
    plugin.reset = plugin_reset;
    plugin.compute = plugin_compute;
    plugin.advance = plugin_advance;
    mjp_registerPlugin(&plugin);
}}
"""

    def script(self) -> str:
        p = self.p
        flags = " ".join(BUILD_FLAGS)
        return f"""\
#!/bin/sh
# build_mujoco_plugin.sh: build {self.library_name}, the MuJoCo actuator plugin
# "{self.name}" (exported by tdcontrol {self.gen.version}), against the headers and the
# libmujoco.so.* of the mujoco Python package that $PYTHON (default python3) imports. Nothing
# is downloaded. Usage:  PYTHON=/path/to/venv/bin/python sh build_mujoco_plugin.sh
# Prints the library's path; load it with mujoco.mj_loadPluginLibrary(path).
set -eu
here=$(CDPATH= cd -- "$(dirname -- "$0")" && pwd)
PYTHON=${{PYTHON:-python3}}
CC=${{CC:-cc}}
mj=$("$PYTHON" -c 'import os, mujoco; print(os.path.dirname(os.path.realpath(mujoco.__file__)))')
lib=
for f in "$mj"/libmujoco.so.* "$mj"/libmujoco.*.dylib; do
    if [ -e "$f" ]; then lib=$f; fi
done
if [ -z "$lib" ] || [ ! -f "$mj/include/mujoco/mjplugin.h" ]; then
    echo "build_mujoco_plugin.sh: no libmujoco or no include/mujoco/mjplugin.h in $mj" >&2
    exit 1
fi
"$CC" {flags} -I"$mj/include" \\
    "$here/{p}.c" "$here/{self.source_name}" "$lib" -Wl,-rpath,"$mj" -lm \\
    -o "$here/{self.library_name}"
echo "$here/{self.library_name}"
"""

    def readme(self) -> str:
        P, gen = self.P, self.gen
        joints = " ".join(f"j{i + 1}" for i in range(gen.n))
        return f"""
## The MuJoCo actuator plugin

`{self.source_name}` registers the actuator plugin `{self.name}` (MuJoCo's `mjplugin.h`)
around this controller. Build it against the installed `mujoco` Python package (its headers and
`libmujoco.so.*`; nothing is downloaded):

    PYTHON=/path/to/venv/bin/python sh build_mujoco_plugin.sh

and load `{self.library_name}` with `mujoco.mj_loadPluginLibrary(path)` before the model:

```xml
<extension>
  <plugin plugin="{self.name}">
    <instance name="tdc">
      <config key="q_d" value="..."/>  <!-- {gen.n} numbers [rad]; or key="trajectory" -->
    </instance>
  </plugin>
</extension>
<actuator>  <!-- one per joint ({joints}), in the controller's joint order -->
  <plugin joint="j1" instance="tdc" gear="1" forcelimited="true" forcerange="-50 50"/>
</actuator>
```

* Attributes: `q_d` (a set point [rad], `dq_d = ddq_d = 0`) or `trajectory` (a file, one row
  `t q_d dq_d ddq_d` per sample, row `k` at `t = k dt`, the last row repeated after the end;
  `tdcontrol.deploy.write_trajectory` writes it), and `velocity` = `difference` (default) or
  `measured` (`qvel`).
* The model's `timestep` must divide `dt` = {float(gen.ctrl.dt)!r} s into a whole number `S`
  of steps. A sample is due at the reset and after every `S`-th `mj_step`; the first
  evaluation of the actuator forces after that (the `mj_forward` that starts the next
  `mj_step`) takes it, and its torque is held through the `S` steps (sample `k` is the state
  after `k S` steps, as in tdcontrol's own MuJoCo loop). An `mj_forward` at the same time
  before the model steps takes the sample again from the state it sees then.
* Each actuator: a hinge or slide joint, `gear="1"`; `forcerange` clamps the torque [N m].
* A refused sample (`{P}_BAD_MEASUREMENT`, `{P}_HOLD_EXPIRED`, ...) gives zero torque until
  the next accepted one (after `{P}_HOLD_EXPIRED`: until `mj_resetData`). A bad configuration
  refuses the model: `mujoco.MjModel` raises a `ValueError` with the plugin's message. The
  plugin state (`d.plugin_state[m.plugin_stateadr[i]:]`) starts
  with: slot, samples, code, fault (1: refused, zero torque), faults, steps, due, time of the
  last sample [s], then the {gen.n} torques held [N m]
  (`tdcontrol.deploy.plugin_state(m, d)` reads it).
* MuJoCo keeps one plugin of a name per process, and a library once loaded stays loaded:
  export a rebuilt controller under another `plugin_name` (`--plugin-name`) into another
  folder to load it beside the old one.
"""

"""Robot arms simulated by the MuJoCo physics engine (an *engine* plant).

:class:`MujocoPlant` wraps a fixed-base MuJoCo model whose joints are all hinges or slides and
drives it in pure torque control: the commanded torque and the disturbance enter through
``qfrc_applied`` (any actuator of the model is switched off, so no position servo sits in the
loop). The engine then integrates eq. (1) of the paper,

.. math:: M(q) \\ddot q + C(q, \\dot q) \\dot q + G(q) + F_r(\\dot q) + \\tau_d = \\tau,

with the friction ``F_r`` made of the joints' viscous damping and Coulomb friction loss.

MuJoCo is imported only when a plant is built, so this module imports without it; building a
plant without MuJoCo raises :class:`~tdcontrol.errors.MissingDependency`.
"""

from __future__ import annotations

import copy as _copy
import operator
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .. import _validate as v
from ..errors import MissingDependency, ParameterError, ShapeError
from .base import Plant

__all__ = ["MujocoPlant", "import_mujoco", "prepare_urdf", "INSTALL_HINT"]

#: What to tell a user who lacks the optional robot dependencies.
INSTALL_HINT = "pip install 'tdcontrol[robots]'"

_OWNER = "MujocoPlant"
_PAYLOAD_BODY = "tdcontrol_payload"
_INTEGRATORS = ("RK4", "Euler", "implicitfast", "model")
#: The engine's integrator names (upper case) as ``integrator`` spells them; the others
#: (``IMPLICIT``, ...) only ``integrator="model"`` keeps.
_INTEGRATOR_SPELLING = {name.upper(): name for name in _INTEGRATORS if name != "model"}
_JOINT_CHOICES = ("all", "actuated")


def import_mujoco():
    """Import and return the ``mujoco`` module.

    Raises:
        MissingDependency: MuJoCo is not installed.
    """
    try:
        import mujoco
    except ImportError as exc:
        raise MissingDependency(
            f"MuJoCo plants need the 'mujoco' package, which is not installed: {INSTALL_HINT}"
        ) from exc
    return mujoco


def prepare_urdf(text: str) -> str:
    """Make a URDF ready for MuJoCo's URDF importer, for dynamics only.

    Visual and collision geometry is removed (the rigid-body dynamics need only the
    ``<inertial>`` blocks, and dropping the meshes means no ``package://`` path has to resolve),
    and a ``<mujoco><compiler .../></mujoco>`` extension asks the importer to keep every link as
    its own body (``fusestatic="false"``) so that flange frames such as ``tool0`` survive.

    Args:
        text: the URDF document.

    Returns:
        The modified URDF document.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ParameterError(f"{_OWNER}: the URDF is not well-formed XML ({exc})",
                             owner=_OWNER, name="urdf") from None
    if root.tag != "robot":
        raise ParameterError(f"{_OWNER}: a URDF must have a <robot> root, got <{root.tag}>",
                             owner=_OWNER, name="urdf", value=root.tag)
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for elem in link.findall(tag):
                link.remove(elem)
    for elem in root.findall("mujoco"):
        root.remove(elem)
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(ext, "compiler", discardvisual="true", fusestatic="false")
    return ET.tostring(root, encoding="unicode")


def _spec_from_source(mujoco, source, urdf: bool | None):
    """An ``MjSpec`` from an ``MjSpec``, a file path or an XML string."""
    if isinstance(source, mujoco.MjSpec):
        return source.copy()
    if isinstance(source, os.PathLike):
        source = str(source)
    if not isinstance(source, str):
        raise v.ParameterTypeError(
            f"{_OWNER}.model must be an MjSpec, a path or an XML string, got {v.fmt(source)}",
            owner=_OWNER, name="model", value=source)
    is_text = source.lstrip().startswith("<")
    if is_text:
        if urdf is None:
            urdf = source.lstrip().startswith("<robot") or "<robot" in source[:2000]
        xml = prepare_urdf(source) if urdf else source
        try:
            return mujoco.MjSpec.from_string(xml)
        except ValueError as exc:
            raise ParameterError(f"{_OWNER}: MuJoCo could not parse the model: {exc}",
                                 owner=_OWNER, name="model") from None
    path = Path(source)
    if not path.is_file():
        raise ParameterError(f"{_OWNER}.path must be an existing file, got {str(path)!r}",
                             owner=_OWNER, name="path", value=source)
    if urdf is None:
        urdf = path.suffix.lower() == ".urdf"
    try:
        if urdf:
            return mujoco.MjSpec.from_string(prepare_urdf(path.read_text()))
        # from_file keeps the file's directory so relative includes and meshes resolve.
        return mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise ParameterError(f"{_OWNER}: MuJoCo could not load {str(path)!r}: {exc}",
                             owner=_OWNER, name="path", value=source) from None


def _attribute(name: str, doc: str) -> property:
    """A read-only property returning the private attribute ``name`` itself."""
    return property(operator.attrgetter(name), doc=doc)


def _engine_array(path: str, doc: str) -> property:
    """A read-only property returning a copy of the engine array at the dotted ``path``
    (``"_data.qpos"``), so that changing the result leaves the simulation untouched."""
    get = operator.attrgetter(path)
    return property(lambda self: get(self).copy(), doc=doc)


def _check_lock(lock) -> tuple:
    """``lock`` (a joint name or a sequence of them) as a tuple of names."""
    if isinstance(lock, str):
        lock = (lock,)
    lock = tuple(lock)
    for j in lock:
        if not isinstance(j, str):
            raise v.ParameterTypeError(
                f"{_OWNER}.lock must be joint names, got {v.fmt(j)}",
                owner=_OWNER, name="lock", value=lock)
    return lock


class MujocoPlant(Plant):
    """A torque-controlled robot arm simulated by MuJoCo.

    The model must have a fixed base and only hinge or slide joints; every remaining joint is
    an actuated arm joint, ``n`` of them, in the model's joint order. Joints to freeze (gripper
    fingers, say) are listed in ``lock``: they are deleted from the model before compiling, which
    welds their child link to its parent at the joint's reference position (0 for a URDF) while
    keeping its mass.

    **Torque.** ``tau`` is written to ``qfrc_applied`` (the model's own actuators are disabled),
    after clipping to :attr:`torque_limit`; the disturbance ``tau_d`` of eq. (1) is subtracted
    there too.

    **Friction.** Each joint has viscous damping ``Fv`` (MuJoCo ``damping``) and Coulomb
    friction ``Fc`` (MuJoCo ``frictionloss``): the model's values plus the extra ``damping`` and
    ``frictionloss`` given here, optionally scaled by ``friction_scale``. :meth:`friction`
    reports ``Fv dq + Fc sgn(dq)`` from the engine's own arrays. MuJoCo enforces friction loss as
    a soft constraint, so its force equals ``Fc sgn(dq)`` exactly while the joint slides and lies
    in ``[-Fc, Fc]`` (sticking) when it is nearly at rest; the constraint's time constant is set
    to twice the engine step, the smallest MuJoCo accepts, to make that stick band as narrow as
    the integrator allows.

    **Integrator.** ``RK4`` by default: with contacts off, the arm's dynamics are smooth and
    non-stiff at the step sizes used here (``dt / substeps``, typically 0.1 ms), so the
    fourth-order method keeps the plant's own integration error orders of magnitude below the
    tracking errors being studied. ``implicitfast`` (first order, implicit in the damping) is
    available for very stiff damping or long steps.

    **Other engine effects** that eq. (1) does not have are off: contacts (unless
    ``contacts=True``) and joint-limit constraints (unless ``joint_limits=True``). Joint springs
    and gravity compensation of the model, if any, are position forces and are reported in
    :meth:`bias`. Gravity is the model's (URDF: 9.81 m/s^2 along -z).

    Args:
        model: an ``mujoco.MjSpec``, a path to an MJCF or URDF file, or an MJCF/URDF string.
        name: a label for reports (default: the model's name).
        lock: names of joints to weld in place.
        flange: name of the body the payload is attached to (default: the body of the last
            joint).
        damping: extra viscous friction [N m s/rad], scalar or per joint, added to the model's.
        frictionloss: extra Coulomb friction [N m], scalar or per joint, added to the model's.
        friction_scale: factor on the total damping and friction loss (a friction error of a
            nominal model), scalar or per joint.
        mass_scale: factor on every link's mass and inertia (a mass error of a nominal model).
        torque_limit: ``"model"`` (from the description: URDF effort limits, a joint's
            ``actuatorfrcrange`` or the ``ctrlrange`` of a motor on it), ``None`` (no limit), or a
            positive scalar or per-joint limit [N m].
        payload_mass: point mass [kg] attached to the flange from ``payload_time`` on.
        payload_time: when the payload is attached [s].
        payload_offset: position of the payload in the flange frame [m], shape (3,).
        integrator: ``"RK4"``, ``"Euler"`` (semi-implicit Euler, first order),
            ``"implicitfast"`` or ``"model"`` (the model's own, unchanged).
        joints: which joints are the arm: ``"all"`` (every joint not in ``lock``),
            ``"actuated"`` (the joints an actuator drives through a joint transmission; all of
            them if the model has no actuator, as a URDF), or a sequence of joint names. The
            other joints are locked as with ``lock``.
        timestep: ``None`` (the engine steps ``dt / substeps``, set at every ``advance``) or
            ``"model"`` (keep the model's ``opt.timestep``; ``advance`` takes
            ``dt / timestep`` steps, which must be a whole number, and ignores ``substeps``).
        contacts: keep contact forces (off by default).
        joint_limits: enforce the model's joint limits as constraints (off by default).
        home: a default configuration [rad], shape (n,) (default: the model's ``qpos0``
            clipped into the joint limits).
        urdf: whether a string or file is a URDF (default: guessed from the root tag or the
            suffix).
    """

    #: :meth:`advance` takes ``effects=`` (plant effects applied per engine step).
    takes_effects = True

    @property
    def advance_takes_rows(self) -> bool:
        """Whether :meth:`advance` takes the disturbance's rows at the loop's substeps: not with
        ``timestep="model"``, where the engine steps are the model's, not ``substeps``."""
        return not self._keep_timestep

    def __init__(self, model, *, name: str | None = None, lock=(), flange: str | None = None,
                 damping=0.0, frictionloss=0.0, friction_scale=1.0, mass_scale=1.0,
                 torque_limit="model", payload_mass=0.0, payload_time=0.0,
                 payload_offset=(0.0, 0.0, 0.0), integrator: str = "RK4", joints="all",
                 timestep: str | None = None,
                 contacts: bool = False, joint_limits: bool = False, home=None,
                 urdf: bool | None = None):
        self._mj = import_mujoco()
        spec = _spec_from_source(self._mj, model, urdf)
        # Keep a pristine copy: copy() and nominal() rebuild from it with other options.
        self._source = spec.copy()
        lock = _check_lock(lock)
        self._set_scalar_options(integrator, contacts, joint_limits, payload_mass,
                                 payload_time, payload_offset, mass_scale, timestep)
        base = self._compile(spec, joints, lock, flange)
        self.name = name if name is not None else (spec.modelname or "mujoco")
        self._apply_friction(base, damping, frictionloss, friction_scale)
        self._torque_limit = self._resolve_torque_limit(base, torque_limit)
        self._neg_torque_limit = None if self._torque_limit is None else -self._torque_limit
        self._joint_range = np.where(base.jnt_limited[:, None].astype(bool), base.jnt_range,
                                     np.array([-np.inf, np.inf]))
        self._joint_range.setflags(write=False)
        self._configure_engine(base)
        self._build_models(base)
        self._allocate_buffers(base, home)
        # ``lock``, ``flange`` and ``home`` as resolved: every locked joint, the flange body's
        # name and the home configuration [rad].
        self._options = dict(name=name, lock=self.locked, flange=self.flange, damping=damping,
                             frictionloss=frictionloss, friction_scale=friction_scale,
                             mass_scale=mass_scale, torque_limit=torque_limit,
                             payload_mass=payload_mass, payload_time=payload_time,
                             payload_offset=tuple(self.payload_offset), integrator=integrator,
                             joints=joints if isinstance(joints, str) else tuple(joints),
                             timestep=timestep,
                             contacts=contacts, joint_limits=joint_limits,
                             home=tuple(self.home))
        self.reset(self.home, np.zeros(self.n))

    # ----------------------------------------------------------------------------------------
    # construction steps of __init__, in order

    def _set_scalar_options(self, integrator, contacts, joint_limits, payload_mass,
                            payload_time, payload_offset, mass_scale, timestep) -> None:
        """Validate and store the scalar options: integrator, engine switches, payload
        (mass [kg], time [s], offset [m]), mass scale and timestep mode."""
        self.integrator = v.check_choice(_OWNER, "integrator", integrator, _INTEGRATORS)
        self.contacts = v.check_bool(_OWNER, "contacts", contacts)
        self.enforce_joint_limits = v.check_bool(_OWNER, "joint_limits", joint_limits)
        self.payload_mass = v.check_number(_OWNER, "payload_mass", payload_mass, lo=0.0)
        self.payload_time = v.check_number(_OWNER, "payload_time", payload_time)
        self.payload_offset = v.check_array(_OWNER, "payload_offset", payload_offset, (3,))
        self.payload_offset.setflags(write=False)
        self.mass_scale = v.check_number(_OWNER, "mass_scale", mass_scale, lo=0.0, lo_open=True)
        if timestep is not None:
            v.check_choice(_OWNER, "timestep", timestep, ("model",))
        self._keep_timestep = timestep == "model"

    def _compile(self, spec, joints, lock, flange):
        """Select the arm's joints, weld the others, add the payload body and compile: the
        checked ``MjModel`` (without payload mass). Sets ``selection``, ``locked``,
        ``locked_carrying``, ``n``, ``flange``, ``joint_names`` and the payload body's id."""
        self.selection, lock = self._select_joints(spec, joints, lock)
        self.locked = tuple(lock)
        self.locked_carrying = _locked_carrying(spec, self.locked)
        self._lock_joints(spec, lock)
        flange = self._add_payload_body(spec, flange)
        try:
            base = spec.compile()
        except ValueError as exc:
            raise ParameterError(f"{_OWNER}: MuJoCo could not compile the model: {exc}",
                                 owner=_OWNER, name="model") from None
        self._check_structure(base)
        self.n = base.nv
        self.flange = flange
        self.joint_names = tuple(base.joint(i).name for i in range(base.njnt))
        mj = self._mj
        self._payload_id = mj.mj_name2id(base, mj.mjtObj.mjOBJ_BODY, _PAYLOAD_BODY)
        return base

    def _apply_friction(self, base, damping, frictionloss, friction_scale) -> None:
        """Friction: the description's values, plus the extras (viscous [N m s/rad], Coulomb
        [N m]), times the scale, written into ``base``."""
        n = self.n
        extra_v = v.check_per_joint(_OWNER, "damping", damping, n, lo=0.0)
        extra_c = v.check_per_joint(_OWNER, "frictionloss", frictionloss, n, lo=0.0)
        fscale = v.check_per_joint(_OWNER, "friction_scale", friction_scale, n, lo=0.0)
        self.model_damping = base.dof_damping.copy()
        self.model_frictionloss = base.dof_frictionloss.copy()
        self.extra_damping, self.extra_frictionloss, self.friction_scale = extra_v, extra_c, fscale
        base.dof_damping[:] = fscale * (self.model_damping + extra_v)
        base.dof_frictionloss[:] = fscale * (self.model_frictionloss + extra_c)
        # Higher-order damping terms (MuJoCo >= 3.4), if the model has any, scale alike.
        poly = getattr(base, "dof_dampingpoly", None)
        self._dampingpoly = None
        if poly is not None and np.any(poly != 0.0):
            poly[:] = np.asarray(poly) * fscale.reshape((n,) + (1,) * (np.ndim(poly) - 1))
            self._dampingpoly = np.array(poly, dtype=float).reshape(n, -1)

    def _configure_engine(self, base) -> None:
        """Engine switches, integrator and mass scale of ``base``."""
        mujoco = self._mj
        # Torque control: actuators off, everything through qfrc_applied. Autoreset off so a
        # diverging simulation shows NaN instead of silently restarting at qpos0.
        flags = mujoco.mjtDisableBit
        off = int(flags.mjDSBL_ACTUATION) | int(flags.mjDSBL_AUTORESET)
        if not self.contacts:
            off |= int(flags.mjDSBL_CONTACT)
        if not self.enforce_joint_limits:
            off |= int(flags.mjDSBL_LIMIT)
        base.opt.disableflags = (int(base.opt.disableflags) | off) & ~int(flags.mjDSBL_GRAVITY)
        if self.integrator == "model":
            self.integrator = mujoco.mjtIntegrator(int(base.opt.integrator)).name[6:]
            self._integrator_source = "model"
        else:
            base.opt.integrator = int(getattr(mujoco.mjtIntegrator,
                                              "mjINT_" + self.integrator.upper()))
            self._integrator_source = "set"
        if self.mass_scale != 1.0:
            keep = np.arange(base.nbody) != self._payload_id
            base.body_mass[keep] *= self.mass_scale
            base.body_inertia[keep] *= self.mass_scale

    def _build_models(self, base) -> None:
        """The model without the payload (``base``) and the one with it (a copy with the
        payload body's mass set), their derived constants up to date."""
        self._set_const(base)
        self._model_free = base
        if self.payload_mass > 0.0:
            loaded = _copy.deepcopy(base)
            loaded.body_mass[self._payload_id] = self.payload_mass
            self._set_const(loaded)
            self._model_loaded = loaded
        else:
            self._model_loaded = base

    def _allocate_buffers(self, base, home) -> None:
        """The simulation and scratch data, the per-sample buffers and the home configuration
        [rad] (default: ``qpos0`` clipped into the joint limits)."""
        n = self.n
        self._data = self._mj.MjData(base)
        self._scratch = self._mj.MjData(base)
        self._step = None
        self.applied_torque = np.zeros(n)
        #: The engine's acceleration [rad/s^2] at the start of the last :meth:`advance` (state,
        #: torque and disturbance at ``t``, friction constraint included), shape (n,).
        self.start_accel = np.full(n, np.nan)
        if home is None:
            lo, hi = self._joint_range[:, 0], self._joint_range[:, 1]
            home = np.clip(base.qpos0, lo, hi)
        self.home = v.check_array(_OWNER, "home", home, (n,))
        self.home.setflags(write=False)

    # ----------------------------------------------------------------------------------------
    # construction helpers

    @classmethod
    def from_file(cls, path, *, joints="actuated", integrator: str = "model",
                  timestep: str | None = "model", **options) -> MujocoPlant:
        """Load a plant from an MJCF (``.xml``) or URDF (``.urdf``) file, as the file means it.

        Unlike the constructor's defaults (which the bundled robots use), a model loaded from a
        file keeps its own integrator and timestep, and its arm is the joints its actuators
        drive: a target or object joint of a task model is locked at its reference position
        (``qpos0``) instead of becoming an "arm joint" without a torque limit. The torque
        limit of each joint comes from its motor (``ctrlrange * gear``, ``forcerange``) or its
        ``actuatorfrcrange``. What the plant still changes, always: actuators off (the torque
        goes to ``qfrc_applied``), contacts and joint-limit constraints off unless asked
        (``contacts=True``, ``joint_limits=True``); the repr says all of it.

        Args:
            path: the file. A URDF's visual and collision geometry is discarded (see
                :func:`prepare_urdf`); an MJCF is loaded as it is, relative to its directory.
            joints: ``"actuated"`` (default), ``"all"`` or joint names (see
                :class:`MujocoPlant`).
            integrator: ``"model"`` (default) or one to impose (``"RK4"``, ``"implicitfast"``).
            timestep: ``"model"`` (default) or None (``dt / substeps``).
            **options: other keyword arguments of :class:`MujocoPlant`.
        """
        if not isinstance(path, str | os.PathLike):
            raise v.ParameterTypeError(f"{_OWNER}.path must be a file path, got {v.fmt(path)}",
                                       owner=_OWNER, name="path", value=path)
        text = str(path)
        if text.lstrip().startswith("<"):
            raise ParameterError(f"{_OWNER}.path must be a file path, got an XML string "
                                 "(pass the string to MujocoPlant(...) instead)",
                                 owner=_OWNER, name="path")
        p = Path(text)
        if not p.is_file():
            raise ParameterError(f"{_OWNER}.path must be an existing file, got {text!r}",
                                 owner=_OWNER, name="path", value=path)
        return cls(p, joints=joints, integrator=integrator, timestep=timestep, **options)

    def _select_joints(self, spec, joints, lock):
        """How the arm was chosen (``"all"``, ``"actuated"``, ``"given"``, or ``"all (no
        actuators)"``) and every joint to lock: ``lock`` plus the joints not selected."""
        names = [j.name for j in spec.joints]
        lock = tuple(lock)
        if isinstance(joints, str):
            v.check_choice(_OWNER, "joints", joints, _JOINT_CHOICES)
            if joints == "all":
                return "all", lock
            trn_joint = int(self._mj.mjtTrn.mjTRN_JOINT)
            driven = {a.target for a in spec.actuators if int(a.trntype) == trn_joint}
            if not driven:
                return "all (no actuators)", lock
            keep, how = [n for n in names if n in driven], "actuated"
        else:
            try:
                keep = list(joints)
            except TypeError:
                raise v.ParameterTypeError(
                    f"{_OWNER}.joints must be 'all', 'actuated' or joint names, got "
                    f"{v.fmt(joints)}", owner=_OWNER, name="joints", value=joints) from None
            for j in keep:
                if not isinstance(j, str) or j not in names:
                    hint = v.closest(j, names) if isinstance(j, str) else None
                    msg = (f"{_OWNER}.joints: no joint named {j!r}; joints: "
                           f"{', '.join(names)}")
                    if hint:
                        msg += f" (did you mean {hint!r}?)"
                    raise ParameterError(msg, owner=_OWNER, name="joints", value=j)
            how = "given"
        extra = [n for n in names if n not in keep and n not in lock]
        return how, lock + tuple(extra)

    def _lock_joints(self, spec, lock):
        names = [j.name for j in spec.joints]
        for jname in lock:
            if jname not in names:
                hint = v.closest(jname, names)
                msg = (f"{_OWNER}.lock: no joint named {jname!r}; joints: {', '.join(names)}")
                if hint:
                    msg += f" (did you mean {hint!r}?)"
                raise ParameterError(msg, owner=_OWNER, name="lock", value=jname)
        locked = set(lock)
        for act in list(spec.actuators):
            if act.target in locked:
                spec.delete(act)
        # URDF mimic joints (the Panda's second finger) become joint equalities.
        for eq in list(spec.equalities):
            if eq.name1 in locked or eq.name2 in locked:
                spec.delete(eq)
        for j in list(spec.joints):
            if j.name in locked:
                spec.delete(j)
        if locked:
            # A keyframe's qpos has the old number of joints and would not compile.
            for key in list(spec.keys):
                spec.delete(key)

    def _add_payload_body(self, spec, flange):
        if flange is None:
            joints = list(spec.joints)
            if not joints:
                raise ParameterError(f"{_OWNER}: the model has no joints", owner=_OWNER,
                                     name="model")
            body = joints[-1].parent
        else:
            if not isinstance(flange, str):
                raise v.ParameterTypeError(
                    f"{_OWNER}.flange must be a body name, got {v.fmt(flange)}",
                    owner=_OWNER, name="flange", value=flange)
            body = spec.body(flange)
            if body is None:
                names = [b.name for b in spec.bodies if b.name]
                hint = v.closest(flange, names)
                msg = f"{_OWNER}.flange: no body named {flange!r}; bodies: {', '.join(names)}"
                if hint:
                    msg += f" (did you mean {hint!r}?)"
                raise ParameterError(msg, owner=_OWNER, name="flange", value=flange)
        # A massless child body at the payload's position: its mass is switched on at
        # payload_time by stepping a second compiled model (same structure, same MjData layout).
        pb = body.add_body(name=_PAYLOAD_BODY, pos=list(self.payload_offset))
        pb.explicitinertial = True
        # An unset inertial position (NaN in the spec) would not put the mass at the origin.
        pb.ipos = [0.0, 0.0, 0.0]
        pb.iquat = [1.0, 0.0, 0.0, 0.0]
        pb.mass = 0.0
        pb.inertia = [0.0, 0.0, 0.0]
        return body.name

    def _check_structure(self, m):
        mj = self._mj
        if m.nv == 0:
            raise ParameterError(f"{_OWNER}: the model has no movable joints", owner=_OWNER,
                                 name="model")
        ok_types = (int(mj.mjtJoint.mjJNT_HINGE), int(mj.mjtJoint.mjJNT_SLIDE))
        bad = [m.joint(i).name or f"#{i}" for i in range(m.njnt)
               if int(m.jnt_type[i]) not in ok_types]
        if bad or m.nq != m.nv:
            raise ParameterError(
                f"{_OWNER}: only fixed-base arms with hinge or slide joints are supported; "
                f"free or ball joints: {', '.join(bad)} (lock them or remove them)",
                owner=_OWNER, name="model", value=bad)

    def _resolve_torque_limit(self, m, torque_limit):
        n = self.n
        if isinstance(torque_limit, str):
            v.check_choice(_OWNER, "torque_limit", torque_limit, ("model",))
            lim = np.full(n, np.inf)
            for i in range(m.njnt):
                dof = m.jnt_dofadr[i]
                if m.jnt_actfrclimited[i]:
                    lo, hi = m.jnt_actfrcrange[i]
                    if hi > lo:
                        lim[dof] = min(abs(lo), abs(hi))
            # A motor on a joint (gain only, no bias) limits the torque through its ctrlrange.
            mj = self._mj
            for a in range(m.nu):
                if (int(m.actuator_trntype[a]) != int(mj.mjtTrn.mjTRN_JOINT)
                        or int(m.actuator_gaintype[a]) != int(mj.mjtGain.mjGAIN_FIXED)
                        or int(m.actuator_biastype[a]) != int(mj.mjtBias.mjBIAS_NONE)):
                    continue
                dof = m.jnt_dofadr[m.actuator_trnid[a, 0]]
                gain = abs(m.actuator_gainprm[a, 0] * m.actuator_gear[a, 0])
                bounds = []
                if m.actuator_ctrllimited[a]:
                    bounds.append(gain * np.max(np.abs(m.actuator_ctrlrange[a])))
                if m.actuator_forcelimited[a]:
                    bounds.append(np.max(np.abs(m.actuator_forcerange[a])) *
                                  abs(m.actuator_gear[a, 0]))
                if bounds and np.isinf(lim[dof]) and min(bounds) > 0.0:
                    lim[dof] = min(bounds)
            if np.all(np.isinf(lim)):
                return None
            lim.setflags(write=False)
            return lim
        if torque_limit is None:
            return None
        lim = v.check_per_joint(_OWNER, "torque_limit", torque_limit, n, lo=0.0, lo_open=True)
        return lim

    def _set_const(self, m):
        # Derived constants (subtree masses, constraint scalings) follow the masses set above.
        self._mj.mj_setConst(m, self._mj.MjData(m))

    # ----------------------------------------------------------------------------------------
    # copies

    def options(self) -> dict:
        """The keyword arguments this plant was built with (for :meth:`copy`)."""
        return dict(self._options)

    def copy(self, **overrides) -> MujocoPlant:
        """A new, independent plant from the same description, with some options changed.

        Args:
            **overrides: keyword arguments of :class:`MujocoPlant` to change.
        """
        v.check_no_unknown(f"{_OWNER}.copy", overrides, self._options)
        opts = {**self._options, **overrides}
        return MujocoPlant(self._source, **opts)

    def nominal(self, mass_scale=1.0, friction_scale=1.0, **overrides) -> MujocoPlant:
        """The model a model-based controller is handed: a copy without the payload.

        Args:
            mass_scale: factor on every link's mass and inertia (1 = exact masses).
            friction_scale: factor on every joint's damping and friction loss, scalar or per
                joint (1 = exact friction, 0 = friction unknown).
            **overrides: other options of :class:`MujocoPlant`.
        """
        return self.copy(payload_mass=0.0, mass_scale=mass_scale,
                         friction_scale=friction_scale, **overrides)

    # ----------------------------------------------------------------------------------------
    # properties

    def __repr__(self):
        # Every ``name=value`` shows a value the parameter of that name accepts (the engine's
        # "EULER" is the parameter's "Euler"); what the value stands for follows in words.
        integrator = _INTEGRATOR_SPELLING.get(self.integrator.upper())
        own = "" if integrator is not None else f" ({self.integrator.lower()})"
        text = (f"MujocoPlant({self.name!r}, n={self.n}, "
                f"integrator={integrator or 'model'!r}{own}, "
                f"payload_mass={self.payload_mass:g}")
        if self.selection != "all" or self.locked:
            # Say which joints are the arm and which were welded, and what the plant kept.
            text += (f", joints={list(self.joint_names)} ({self.selection}), "
                     f"lock={list(self.locked)}")
        if self._keep_timestep or self._integrator_source == "model":
            step = (f"timestep='model' ({self._model_free.opt.timestep:g} s)"
                    if self._keep_timestep else "timestep=None (dt / substeps)")
            text += (f", {step}, integrator from the "
                     f"{'model' if self._integrator_source == 'model' else 'caller'}, "
                     f"contacts={self.contacts}, "
                     f"joint_limits={self.enforce_joint_limits}")
        return text + ")"

    def kinematics(self, site: str | None = None, body: str | None = None,
                   offset=(0.0, 0.0, 0.0)):
        """The end effector's kinematics (no dynamics) for a task-space controller.

        Args:
            site: a site of the model, or None. body: a body (used when ``site`` is None;
                default the flange, :attr:`flange`). offset: a point fixed in ``body`` [m].

        Returns:
            A :class:`~tdcontrol.plants.mujoco_kinematics.MujocoKinematics`.
        """
        from .mujoco_kinematics import MujocoKinematics

        if site is None and body is None:
            body = self.flange
        return MujocoKinematics(self._mj, self._model_free, site=site, body=body, offset=offset)

    model = _attribute(
        "_model_free",
        "The compiled ``mujoco.MjModel`` (without the payload). Read it, don't change it.")
    data = _attribute("_data", "The simulation's ``mujoco.MjData``.")
    torque_limit = _attribute(
        "_torque_limit",
        "Per-joint torque limit [N m], shape (n,), or None; torques are clipped to it.")
    joint_limits = _attribute(
        "_joint_range",
        "Joint position limits [rad or m], shape (n, 2); ``-inf, inf`` where unlimited.")
    damping = _engine_array(
        "_model_free.dof_damping",
        "Total viscous friction ``Fv`` the engine applies [N m s/rad], shape (n,).")
    frictionloss = _engine_array(
        "_model_free.dof_frictionloss",
        "Total Coulomb friction ``Fc`` the engine applies [N m], shape (n,).")
    q = _engine_array("_data.qpos", "Current joint positions [rad], shape (n,).")
    dq = _engine_array("_data.qvel", "Current joint velocities [rad/s], shape (n,).")

    @property
    def time(self) -> float:
        """Current simulation time [s]."""
        return float(self._data.time)

    def payload_on(self, t: float) -> bool:
        """Whether the payload is attached at time ``t`` [s]."""
        return self.payload_mass > 0.0 and t >= self.payload_time

    def _model_at(self, t: float):
        return self._model_loaded if self.payload_on(t) else self._model_free

    # ----------------------------------------------------------------------------------------
    # dynamics terms (on a scratch MjData so that the simulated state is untouched)

    def _eval(self, q, dq, t):
        m = self._model_at(t)
        d = self._scratch
        d.qpos[:] = v.check_array(_OWNER, "q", q, (self.n,))
        d.qvel[:] = 0.0 if dq is None else v.check_array(_OWNER, "dq", dq, (self.n,))
        d.qfrc_applied[:] = 0.0
        self._mj.mj_forward(m, d)
        return m, d

    def mass_matrix(self, q, t: float = np.inf) -> np.ndarray:
        """``M(q)`` [kg m^2] from the engine (``mj_fullM``), shape (n, n), joint armature
        (rotor inertia) included if the model has any.

        Args:
            q: joint positions [rad], shape (n,).
            t: time [s]; the payload is included when ``t >= payload_time`` (default: yes).
        """
        m, d = self._eval(q, None, t)
        M = np.zeros((self.n, self.n))
        _full_m(self._mj, m, d, M)
        return M

    def bias(self, q, dq, t: float = np.inf) -> np.ndarray:
        """``C(q, dq) dq + G(q)`` [N m] from the engine, shape (n,), without friction.

        This is MuJoCo's ``qfrc_bias`` minus the passive forces other than damping (joint
        springs, gravity compensation, fluid forces; all zero for the bundled robots).

        Args:
            q: joint positions [rad], shape (n,).
            dq: joint velocities [rad/s], shape (n,).
            t: time [s]; the payload is included when ``t >= payload_time`` (default: yes).
        """
        m, d = self._eval(q, dq, t)
        return d.qfrc_bias - (d.qfrc_passive - d.qfrc_damper)

    def gravity(self, q, t: float = np.inf) -> np.ndarray:
        """``G(q)`` [N m], shape (n,)."""
        return self.bias(q, np.zeros(self.n), t)

    def friction(self, dq) -> np.ndarray:
        """``Fr(dq) = Fv dq + Fc sgn(dq)`` [N m], shape (n,), from the engine's own arrays.

        The engine applies exactly this while a joint slides; at (near) rest its friction-loss
        constraint can hold any torque in ``[-Fc, Fc]``.
        """
        dq = v.check_array(_OWNER, "dq", dq, (self.n,))
        m = self._model_free
        fr = m.dof_damping * dq + m.dof_frictionloss * np.sign(dq)
        if self._dampingpoly is not None:
            # MuJoCo's higher-order damping terms: c_k sgn(v) |v|^(k+2).
            powers = np.abs(dq)[:, None] ** (np.arange(self._dampingpoly.shape[1]) + 2)
            fr = fr + np.sign(dq) * np.sum(self._dampingpoly * powers, axis=1)
        return fr

    # ----------------------------------------------------------------------------------------
    # simulation

    def reset(self, q0, dq0=None) -> None:
        """Put the arm at ``q0`` [rad] with velocity ``dq0`` [rad/s] (default 0), time 0."""
        q0 = v.check_array(_OWNER, "q0", q0, (self.n,))
        dq0 = np.zeros(self.n) if dq0 is None else v.check_array(_OWNER, "dq0", dq0, (self.n,))
        d = self._data
        self._mj.mj_resetData(self._model_free, d)
        d.qpos[:] = q0
        d.qvel[:] = dq0
        self.applied_torque = np.zeros(self.n)
        self._mj.mj_forward(self._model_at(0.0), d)

    def engine_step(self, dt: float, substeps: int) -> float:
        """The engine's step [s] of :meth:`advance` for samples of ``dt`` [s] in ``substeps``:
        ``dt / substeps``, or the model's timestep with ``timestep="model"``."""
        return float(self._model_free.opt.timestep) if self._keep_timestep else dt / substeps

    def _set_step(self, h: float) -> None:
        if self._step == h:
            return
        models = {id(self._model_free): self._model_free, id(self._model_loaded):
                  self._model_loaded}
        for m in models.values():
            m.opt.timestep = h
            # Narrowest stick band of the friction-loss constraint MuJoCo allows (refsafe).
            m.dof_solref[:, 0] = 2.0 * h
            m.dof_solref[:, 1] = 1.0
        self._step = h

    def clip(self, tau) -> np.ndarray:
        """``tau`` [N m] clipped to :attr:`torque_limit`, shape (n,)."""
        tau = np.asarray(tau, dtype=float)
        if self._torque_limit is None:
            return tau.copy()
        # np.clip's result, bit for bit, at a fifth of its call overhead.
        return np.minimum(np.maximum(tau, self._neg_torque_limit), self._torque_limit)

    def advance(self, t: float, tau, dt: float, substeps: int = 1, disturbance=None, *,
                effects=None) -> tuple:
        """Hold ``tau`` for ``dt`` seconds, in ``substeps`` engine steps of ``dt / substeps``.

        Args:
            t: time at the start [s].
            tau: commanded torque [N m], shape (n,); clipped to :attr:`torque_limit`.
            dt: how long to hold it [s].
            substeps: engine steps in ``dt``.
            disturbance: ``tau_d`` [N m] at the start of every engine step, subtracted from the
                torque as in eq. (1): a callable ``disturbance(t_sub) -> (n,)``, an array of
                shape (substeps, n) (row ``j`` at ``t + j dt / substeps``), or None.
            effects: plant effects (:class:`tdcontrol.simulation.effects.EngineEffects`), or
                None: each engine step applies ``effects.step(q, dq, tau_c, h) - tau_d``, the
                torque the effects let through from the step's start state, instead of
                ``tau_c - tau_d`` (``tau_c`` the clipped command).

        Returns:
            ``(q, dq)`` at ``t + dt``: new arrays [rad], [rad/s], shape (n,).
        """
        n = self.n
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (n,):
            raise ShapeError(f"{_OWNER}.tau: expected shape ({n},), got shape {tau.shape}",
                             owner=_OWNER, name="tau", value=tau)
        dt = v.check_number(_OWNER, "dt", dt, lo=0.0, lo_open=True)
        substeps = v.check_int(_OWNER, "substeps", substeps, lo=1)
        rows = None
        if disturbance is not None and not callable(disturbance):
            rows = disturbance
            disturbance = None
        if self._keep_timestep:
            h = float(self._model_free.opt.timestep)
            substeps = round(dt / h)
            if substeps < 1 or abs(substeps * h - dt) > 1e-9 * dt:
                raise ParameterError(
                    f"{_OWNER}.dt must be a whole number of the model's timestep "
                    f"({v.fmt(h)} s) with timestep='model', got {v.fmt(dt)} s",
                    owner=_OWNER, name="dt", value=dt)
        else:
            h = dt / substeps
            self._set_step(h)
        if rows is not None:
            try:
                rows = np.asarray(rows, dtype=float)
            except (TypeError, ValueError):
                raise v.ParameterTypeError(
                    f"{_OWNER}.disturbance must be a callable, an array of shape ({substeps}, "
                    f"{n}) or None, got {v.fmt(rows)}", owner=_OWNER, name="disturbance",
                    value=rows) from None
            if rows.shape != (substeps, n):
                raise ShapeError(
                    f"{_OWNER}.disturbance: expected a callable or shape ({substeps}, {n}), "
                    f"got shape {rows.shape}", owner=_OWNER, name="disturbance", value=rows)
        tau_c = self.clip(tau)
        self.applied_torque = tau_c
        d = self._data
        step = self._mj.mj_step
        m = self._model_at(t)
        if effects is None and disturbance is None and m is self._model_at(
                t + (substeps - 1) * h):
            # One model for the whole sample (no payload switch inside it): no Python between
            # the engine steps when the applied force is constant, one row copy otherwise.
            d.time = t
            if rows is None:
                d.qfrc_applied[:] = tau_c
                self._first_step(m, d)
                if substeps > 1:
                    step(m, d, nstep=substeps - 1)
            else:
                applied = tau_c - rows
                d.qfrc_applied[:] = applied[0]
                self._first_step(m, d)
                for k in range(1, substeps):
                    d.time = t + k * h  # as the generic loop sets it, bit for bit
                    d.qfrc_applied[:] = applied[k]
                    step(m, d)
            d.time = t + dt
            return d.qpos.copy(), d.qvel.copy()
        # The generic loop, one engine step at a time; with plant effects their torque of each
        # step from its start state, as the compiled loop (simulation.mujoco_loop) applies it.
        for k in range(substeps):
            tk = t + k * h
            d.time = tk
            u = tau_c if effects is None else effects.step(d.qpos, d.qvel, tau_c, h)
            if disturbance is None:
                d.qfrc_applied[:] = u if rows is None else u - rows[k]
            else:
                tau_d = np.asarray(disturbance(tk), dtype=float)
                if tau_d.shape != (n,):
                    raise ShapeError(
                        f"{_OWNER}.disturbance: expected shape ({n},), got shape {tau_d.shape}",
                        owner=_OWNER, name="disturbance", value=tau_d)
                d.qfrc_applied[:] = u - tau_d
            if k == 0:
                self._first_step(self._model_at(tk), d)
            else:
                step(self._model_at(tk), d)
        d.time = t + dt
        return d.qpos.copy(), d.qvel.copy()

    def engine_handles(self, dt: float, substeps: int):
        """The engine's C entry points and this plant's pointers, for a compiled loop that
        does what :meth:`advance` does (same engine calls, same order) without Python between
        the engine steps; the step size is set to ``dt / substeps`` as :meth:`advance` sets it.

        Returns:
            A :class:`~tdcontrol.plants.mujoco_engine.EngineHandles`, or None where the compiled
            loop does not apply: the engine's shared library is not reachable,
            ``timestep="model"`` (the engine's steps are then not the loop's substeps), or
            ``contacts=True``: an unbounded number of contacts can exhaust the engine's arena,
            a fatal engine error that the bindings turn into ``mujoco.FatalError`` but that
            would end the process inside compiled code.
        """
        from . import mujoco_engine

        if self._keep_timestep or self.contacts:
            return None
        lib = mujoco_engine.engine_library(self._mj)
        if lib is None:
            return None
        self._set_step(dt / substeps)
        ints = self._mj.mjtIntegrator
        kind = {int(ints.mjINT_EULER): mujoco_engine.EULER,
                int(ints.mjINT_RK4): mujoco_engine.RUNGE_KUTTA}.get(
                    int(self._model_free.opt.integrator), mujoco_engine.IMPLICIT)
        d = self._data
        limit = np.zeros(0) if self._torque_limit is None else np.array(self._torque_limit)
        return mujoco_engine.EngineHandles(
            lib=lib, integrator=kind, model_free=self._model_free._address,
            model_loaded=self._model_loaded._address, data=d._address,
            payload_time=self.payload_time if self.payload_mass > 0.0 else np.inf,
            qpos=d.qpos, qvel=d.qvel, qacc=d.qacc, qfrc_applied=d.qfrc_applied,
            torque_limit=limit)

    def engine_advanced(self, time: float, tau_c, start_accel) -> None:
        """Leave the plant as the last :meth:`advance` of a compiled loop would have: the
        data's clock at ``time`` [s] (the end of that sample; the compiled loop lets the engine
        count it instead), ``tau_c`` [N m] the (clipped) torque it held and ``start_accel``
        [rad/s^2] the acceleration it started from."""
        self.applied_torque = np.array(tau_c, dtype=float)
        self.start_accel[:] = start_accel
        self._data.time = time

    def _first_step(self, m, d) -> None:
        """One engine step that keeps the acceleration it starts from in :attr:`start_accel`:
        ``mj_forward`` then the integrator, which is what ``mj_step`` does (its finiteness
        checks aside; autoreset is off), so the state is the same bit for bit."""
        mj = self._mj
        mj.mj_forward(m, d)
        self.start_accel[:] = d.qacc
        # The model's integrator decides ("model" keeps whatever the description chose).
        kind = int(m.opt.integrator)
        ints = mj.mjtIntegrator
        if kind == int(ints.mjINT_RK4):
            mj.mj_RungeKutta(m, d, 4)
        elif kind == int(ints.mjINT_EULER):
            mj.mj_Euler(m, d)
        else:  # implicit and implicitfast
            mj.mj_implicit(m, d)

    def accel(self, t, q, dq, tau, tau_d=None) -> np.ndarray:
        """``ddq`` [rad/s^2] of eq. (1) with the ideal friction model of :meth:`friction`."""
        q = v.check_array(_OWNER, "q", q, (self.n,))
        dq = v.check_array(_OWNER, "dq", dq, (self.n,))
        tau_d = np.zeros(self.n) if tau_d is None else np.asarray(tau_d, dtype=float)
        rhs = self.clip(tau) - tau_d - self.bias(q, dq, t) - self.friction(dq)
        return np.linalg.solve(self.mass_matrix(q, t), rhs)

    def engine_accel(self, t, q, dq, tau, tau_d=None, *, applied=None) -> np.ndarray:
        """``ddq`` [rad/s^2] as the engine computes it (``mj_forward``), friction constraint
        included, on the scratch data. ``applied``: the torque [N m] that reaches the joints
        instead of the clipped ``tau`` (plant effects: what they let through), or None."""
        m, d = self._eval(q, dq, t)
        tau_d = np.zeros(self.n) if tau_d is None else np.asarray(tau_d, dtype=float)
        base = self.clip(tau) if applied is None else np.asarray(applied, dtype=float)
        d.qfrc_applied[:] = base - tau_d
        self._mj.mj_forward(m, d)
        return d.qacc.copy()


def _full_m(mujoco, m, d, out) -> None:
    """Dense ``M`` into ``out``; ``mj_fullM`` took ``(m, dst, qM)`` before MuJoCo 3.3 and takes
    ``(m, d, dst)`` since."""
    try:
        mujoco.mj_fullM(m, d, out)
    except TypeError:
        mujoco.mj_fullM(m, out, d.qM)


def _locked_carrying(spec, locked) -> tuple:
    """``(locked joint, arm joint)`` for each locked joint that lies between the world and a
    joint of the arm (its body is that joint's body or an ancestor of it), with the first such
    arm joint: welding it changes the arm's dynamics (an acrobot's passive joint, a free base)."""
    def chain(body):
        names = []
        while body is not None and body.name != "world":
            names.append(body.name)
            body = body.parent
        return names

    locked = set(locked)
    bodies = {j.name: j.parent.name for j in spec.joints}
    arm = [j for j in spec.joints if j.name not in locked]
    out = []
    for j in spec.joints:
        if j.name not in locked:
            continue
        carried = next((a.name for a in arm if bodies[j.name] in chain(a.parent)), None)
        if carried is not None:
            out.append((j.name, carried))
    return tuple(out)

"""Ready-made robot arms as :class:`~tdcontrol.plants.mujoco.MujocoPlant` s.

``load("panda")`` builds a MuJoCo plant from a robot description shipped with a Python package,
so nothing is downloaded:

* ``panda``: Franka Emika Panda, 7 joints, from ``example-robot-data``'s ``panda.urdf`` with the
  hand; the two finger joints are locked (welded closed, their masses kept). Flange:
  ``panda_link8``.
* ``ur5``: Universal Robots UR5, 6 joints, from ``example-robot-data``'s ``ur5_robot.urdf``.
  Flange: ``tool0``.
* ``iiwa``: KUKA LBR iiwa 14, 7 joints. ``example-robot-data`` does not ship it, so the
  kinematic and inertial parameters of Drake's ``iiwa14_no_collision.urdf`` (BSD-3-Clause,
  Toyota Research Institute), with the KUKA data-sheet torque limits, are built into this module
  and turned into a geometry-free URDF. Flange: ``iiwa_link_ee``.

Every robot is imported through MuJoCo's URDF importer with its visual and collision meshes
discarded: the dynamics need only the links' inertial parameters.

Ready-made scenarios on these arms (a Panda picking up a payload, a UR5 with encoder noise)
live in :mod:`tdcontrol.cases.scenarios` (``tdcontrol.robots.run`` runs one).

Install the optional dependencies with ``pip install 'tdcontrol[robots]'``.
"""

from __future__ import annotations

import importlib.metadata
import inspect
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from .. import _validate as v
from ..errors import MissingDependency

__all__ = ["RobotInfo", "ARMS", "TWO_LINK", "available", "info", "load", "iiwa14_urdf", "data_dir"]

_OWNER = "robots.load"
_ERD = "example-robot-data"
_ERD_ROBOTS = "cmeel.prefix/share/example-robot-data/robots"


@dataclass(frozen=True)
class RobotInfo:
    """What :func:`load` knows about a robot.

    Attributes:
        name: the registry name.
        title: the robot's full name.
        source: ``"example-robot-data"`` (a URDF of that package) or ``"builtin"``.
        path: the URDF inside ``example-robot-data``'s ``robots`` folder, or ``""``.
        n: number of actuated joints.
        lock: joints welded in place (gripper fingers).
        flange: the body payloads are attached to.
        home: a comfortable configuration inside the joint limits [rad], shape (n,).
    """

    name: str
    title: str
    source: str
    path: str
    n: int
    lock: tuple = ()
    flange: str | None = None
    home: tuple = ()


_PI = math.pi
_ROBOTS = {
    "panda": RobotInfo(
        name="panda", title="Franka Emika Panda (with hand, fingers locked)",
        source=_ERD, path="panda_description/urdf/panda.urdf", n=7,
        lock=("panda_finger_joint1", "panda_finger_joint2"), flange="panda_link8",
        home=(0.0, -_PI / 4, 0.0, -3 * _PI / 4, 0.0, _PI / 2, _PI / 4)),
    "ur5": RobotInfo(
        name="ur5", title="Universal Robots UR5", source=_ERD,
        path="ur_description/urdf/ur5_robot.urdf", n=6, flange="tool0",
        home=(0.0, -_PI / 2, _PI / 2, -_PI / 2, -_PI / 2, 0.0)),
    "iiwa": RobotInfo(
        name="iiwa", title="KUKA LBR iiwa 14 R820", source="builtin", path="", n=7,
        flange="iiwa_link_ee", home=(0.0, _PI / 6, 0.0, -_PI / 2, 0.0, _PI / 3, 0.0)),
}


def available() -> list[str]:
    """Names accepted by :func:`load`."""
    return list(_ROBOTS)


#: The paper's arm (:class:`~tdcontrol.plants.two_link.TwoLinkArm`, no MuJoCo needed).
TWO_LINK = "two-link"
#: Every arm a command takes by name (``--robot``): the paper's arm, then the catalogue.
ARMS = (TWO_LINK, *_ROBOTS)


def info(name: str) -> RobotInfo:
    """The registry entry of robot ``name``."""
    return _ROBOTS[v.check_choice(_OWNER, "name", name, _ROBOTS)]


# The iiwa 14 as in Drake's iiwa14_no_collision.urdf: per joint the origin in the parent link
# (xyz [m], rpy [rad]), limits [rad], torque limit [N m]; per link the centre of mass [m],
# mass [kg] and principal inertia about it [kg m^2]. Joint damping 0.5 N m s/rad throughout.
_H = _PI / 2
_IIWA_JOINTS = (
    ((0, 0, 0.1575), (0, 0, 0), 170, 320),
    ((0, 0, 0.2025), (_H, 0, _PI), 120, 320),
    ((0, 0.2045, 0), (_H, 0, _PI), 170, 176),
    ((0, 0, 0.2155), (_H, 0, 0), 120, 176),
    ((0, 0.1845, 0), (-_H, _PI, 0), 170, 110),
    ((0, 0, 0.2155), (_H, 0, 0), 120, 40),
    ((0, 0.081, 0), (-_H, _PI, 0), 175, 40),
)
_IIWA_LINKS = (
    ((-0.1, 0, 0.07), 5.0, (0.05, 0.06, 0.03)),
    ((0, -0.03, 0.12), 5.76, (0.033, 0.0333, 0.0123)),
    ((0.0003, 0.059, 0.042), 6.35, (0.0305, 0.0304, 0.011)),
    ((0, 0.03, 0.13), 3.5, (0.025, 0.0238, 0.0076)),
    ((0, 0.067, 0.034), 3.5, (0.017, 0.0164, 0.006)),
    ((0.0001, 0.021, 0.076), 3.5, (0.01, 0.0087, 0.00449)),
    ((0, 0.0006, 0.0004), 1.8, (0.0049, 0.0047, 0.0036)),
    ((0, 0, 0.02), 1.2, (0.001, 0.001, 0.001)),
)
_IIWA_FLANGE_Z = 0.045
_IIWA_DAMPING = 0.5


def _vec(x) -> str:
    return " ".join(repr(float(c)) for c in x)


def iiwa14_urdf() -> str:
    """A geometry-free URDF of the KUKA LBR iiwa 14 (Drake's parameters)."""
    parts = ['<?xml version="1.0"?>', '<robot name="iiwa14">', '  <link name="base"/>',
             '  <joint name="iiwa_base_joint" type="fixed"><parent link="base"/>'
             '<child link="iiwa_link_0"/></joint>']
    for i, (com, mass, inertia) in enumerate(_IIWA_LINKS):
        ixx, iyy, izz = inertia
        parts.append(
            f'  <link name="iiwa_link_{i}"><inertial><origin xyz="{_vec(com)}" rpy="0 0 0"/>'
            f'<mass value="{mass!r}"/><inertia ixx="{ixx!r}" iyy="{iyy!r}" izz="{izz!r}" '
            'ixy="0" ixz="0" iyz="0"/></inertial></link>')
    for i, (xyz, rpy, limit_deg, effort) in enumerate(_IIWA_JOINTS, start=1):
        lim = math.radians(limit_deg)
        parts.append(
            f'  <joint name="iiwa_joint_{i}" type="revolute"><parent link="iiwa_link_{i - 1}"/>'
            f'<child link="iiwa_link_{i}"/><origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>'
            f'<axis xyz="0 0 1"/><limit lower="{-lim!r}" upper="{lim!r}" effort="{effort}" '
            f'velocity="1.5"/><dynamics damping="{_IIWA_DAMPING}" friction="0"/></joint>')
    parts.append('  <link name="iiwa_link_ee"/>')
    parts.append('  <joint name="iiwa_joint_ee" type="fixed"><parent link="iiwa_link_7"/>'
                 f'<child link="iiwa_link_ee"/><origin xyz="0 0 {_IIWA_FLANGE_Z}" rpy="0 0 0"/>'
                 '</joint>')
    parts.append("</robot>")
    return "\n".join(parts)


def data_dir() -> Path:
    """The ``robots`` folder of the installed ``example-robot-data`` package: its URDFs for
    :meth:`MujocoPlant.from_file <tdcontrol.plants.mujoco.MujocoPlant.from_file>` (``data_dir() /
    "z1_description" / "urdf" / "z1.urdf"``).

    The wheel is built with cmeel and installs its data under ``site-packages/cmeel.prefix``;
    the Python module of the ROS package (which needs pinocchio) is not used.
    """
    try:
        folder = Path(importlib.metadata.distribution(_ERD).locate_file(_ERD_ROBOTS))
        if folder.is_dir():
            return folder
    except importlib.metadata.PackageNotFoundError:
        pass
    # An installation that is not a registered distribution (a source build on sys.path).
    for entry in sys.path:
        folder = Path(entry) / _ERD_ROBOTS
        if folder.is_dir():
            return folder
    raise MissingDependency(
        f"this robot's description comes from the '{_ERD}' package, which is not installed: "
        "pip install 'tdcontrol[robots]'")


def load(name: str, **options):
    """Build the MuJoCo plant of a registered robot.

    Args:
        name: one of :func:`available` (``"panda"``, ``"ur5"``, ``"iiwa"``).
        **options: keyword arguments of :class:`~tdcontrol.plants.mujoco.MujocoPlant`
            (``damping``, ``frictionloss``, ``payload_mass``, ``payload_time``,
            ``payload_offset``, ``torque_limit``, ``integrator``, ...); ``lock``, ``flange`` and
            ``home`` default to the registry's.

    Returns:
        A :class:`~tdcontrol.plants.mujoco.MujocoPlant`.

    Raises:
        ParameterError: unknown robot or option.
        MissingDependency: MuJoCo or example-robot-data is not installed.
    """
    entry = info(name)
    from .mujoco import MujocoPlant, import_mujoco

    allowed = set(inspect.signature(MujocoPlant).parameters) - {"model", "urdf"}
    v.check_no_unknown(_OWNER, options, allowed, "option")
    import_mujoco()
    if entry.source == _ERD:
        path = data_dir() / entry.path
        if not path.is_file():
            raise MissingDependency(
                f"the installed '{_ERD}' has no {entry.path}; "
                "pip install 'tdcontrol[robots]' installs a version that has it")
        model = path
    else:
        model = iiwa14_urdf()
    kwargs = dict(name=entry.name, lock=entry.lock, flange=entry.flange, home=entry.home)
    kwargs.update(options)
    return MujocoPlant(model, urdf=True, **kwargs)

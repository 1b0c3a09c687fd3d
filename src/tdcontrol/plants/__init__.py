"""Plants: the robots the controllers are tested on.

:class:`TwoLinkArm` is the paper's analytic arm; :class:`tdcontrol.plants.mujoco.MujocoPlant`
(extra ``robots``) runs real robot descriptions in MuJoCo.
"""

from .base import Plant
from .two_link import TwoLinkArm

__all__ = ["Plant", "TwoLinkArm"]

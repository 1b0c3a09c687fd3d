"""Plants: the robots the controllers are tested on.

:class:`TwoLinkArm` is the paper's analytic arm; :class:`NumbaPlant` takes your own dynamics as
numba functions; :class:`MujocoPlant` (extra ``robots``) runs real robot descriptions in
MuJoCo. It is loaded on first use, so importing this package does not import MuJoCo.
"""

from .base import Plant
from .numba_plant import NumbaPlant
from .two_link import TwoLinkArm

__all__ = ["Plant", "TwoLinkArm", "NumbaPlant", "MujocoPlant"]


def __getattr__(name):
    if name == "MujocoPlant":
        from .mujoco import MujocoPlant

        return MujocoPlant
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

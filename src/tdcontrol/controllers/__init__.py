"""Controllers: the TDC family (model-free) and a model-based baseline.

Model-free means model-free: no module here imports :mod:`tdcontrol.plants`.
"""

from .antsm import ANTSM
from .base import Controller
from .baselines import ComputedTorque
from .cntsm import CNTSM
from .ntsm import NTSM
from .tdc import TDC

__all__ = ["Controller", "TDC", "NTSM", "CNTSM", "ANTSM", "ComputedTorque"]

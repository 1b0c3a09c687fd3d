"""From simulation to the robot: a C99 export of the controllers and a real-time loop check.

* :func:`export_c` writes portable C99 for a controller of the TDC family that computes, sample
  for sample, the torque :meth:`tdcontrol.controllers.Controller.step` computes.
* :func:`rt_check` runs a controller in a Python loop at a fixed rate against a plant stepped in
  lockstep and measures the loop's period and the step's latency.

This package belongs to the core: it imports the controllers, plants and simulation only.
"""

from .export_c import CExport, export_c
from .rt_check import RtCheckResult, rt_check

__all__ = ["export_c", "CExport", "rt_check", "RtCheckResult"]

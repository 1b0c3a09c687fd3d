"""Compare the four TDC controllers on the paper's case 3 from Python.

Run with ``python examples/compare_controllers.py``; it writes ``case3-overview.png`` and
``case3-zoom.png`` next to where it is run and prints the RMSE per joint.
"""

import numpy as np

from tdcontrol import plotting
from tdcontrol.cases import paper

results = {name: paper.run(3, name) for name in ("antsm", "cntsm", "ntsm", "tdc")}

for name, result in results.items():
    m = result.metrics(windows=paper.WINDOWS[3])
    rmse_deg = np.degrees(m["rmse_after_1s"])
    print(f"{name:6s} RMSE (t >= 1 s): joint 1 {rmse_deg[0]:.3f} deg, "
          f"joint 2 {rmse_deg[1]:.3f} deg")

fig = plotting.case_figure(results, case=3)
plotting.save_figure(fig, "case3-overview", formats=("png",))
fig = plotting.zoom_figure(results, paper.WINDOWS[3], title="Case 3: tracking errors")
plotting.save_figure(fig, "case3-zoom", formats=("png",))

# Every run can be saved and loaded back.
results["antsm"].save("case3-antsm.npz")

"""Speed of the fused loop's plant paths: the paper's (two-link arm and its sine on scalars,
inlined), the two-link arm under a sine plus a step (on scalars), and a ``NumbaPlant`` of the
same arm (arrays). Case 1's trajectory and ANTSM, 5 s runs, best of 7 after a warm-up.

Compare two versions by running this script with each, in turn, with its own warm cache.

    python benchmarks/plant_paths.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import tdcontrol as tc

_TESTS = Path(__file__).resolve().parents[1] / "tests"
sys.path[:0] = [str(_TESTS), str(_TESTS / "plants")]
from test_python_plant import _numba_two_link  # noqa: E402


def best_ms(plant, disturbance, seconds: float, repeats: int = 7) -> float:
    """The best wall time [ms] of ``repeats`` runs of ``seconds`` after one short warm-up."""
    traj, ctrl = tc.paper.trajectory(1), tc.paper.controller("antsm")
    tc.simulate(plant, ctrl, traj, duration=0.01, disturbance=disturbance)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        tc.simulate(plant, ctrl, traj, duration=seconds, disturbance=disturbance)
        times.append(time.perf_counter() - start)
    return 1e3 * min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    seconds = parser.parse_args().seconds
    sine = tc.SineDisturbance(1.0, 0.5)
    cases = {"pair (sine + step)": (tc.paper.arm(), sine + tc.StepDisturbance(5.0, 0.5)),
             "array (NumbaPlant)": (_numba_two_link(), sine),
             "paper": (tc.paper.arm(), sine)}
    for name, (plant, disturbance) in cases.items():
        print(f"{name}: {best_ms(plant, disturbance, seconds):.1f} ms")


if __name__ == "__main__":
    main()

"""Studies: many runs and what is made of them. The public runner (:func:`run_specs`,
:func:`run_chunk`) that every study executes through, the paper's study and ``reproduce``
(:mod:`~tdcontrol.studies.reproduce`), the claims, metric documents, sweeps, tuning, Dask
execution and the report.

The submodules are imported when first used, so that ``import tdcontrol.studies`` stays light.
"""

from .runner import run_chunk, run_specs

__all__ = ["run_chunk", "run_specs"]

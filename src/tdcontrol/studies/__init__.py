"""Studies: many runs and what is made of them. The public runner (:func:`run_specs`,
:func:`run_chunk`) that every study executes through, the paper's study and ``reproduce``
(:mod:`~tdcontrol.studies.reproduce`), the claims, metric documents, sweeps, tuning, Dask
execution and the report.

The submodules are imported when first used, so that ``import tdcontrol.studies`` stays light.

Its modules, by room:

* execution: :mod:`~tdcontrol.studies.runner` (every batch of runs), :mod:`~.distributed` (on
  Dask), ``_forked`` (sets written by forked workers);
* the paper's study: :mod:`~.reproduce` (run and write the study), ``_set_writing`` (the one
  writer of a set of runs), :mod:`~.robot_sets` (the robot scenarios of a study),
  :mod:`~.documents` (metrics documents), :mod:`~.claims` (one :class:`~.claims.Claim` per
  claim), :mod:`~.task_space`, and the report: :mod:`~.report` (its sections),
  :mod:`~.report_blocks` (blocks, Markdown and HTML), :mod:`~.report_scenarios` (the robot
  sections), :mod:`~.report_document` (what it shows, as data), :mod:`~.ranking` (which
  controller tracks best);
* exploration: :mod:`~.sweep` (with ``_sweep_store``), :mod:`~.remark1` (the paper's Remark 1),
  :mod:`~.tuning` (Optuna, with ``optuna_storage``), ``_tuning_common`` (what both share);
* tools: :mod:`~.design` (a new robot's first day), :mod:`~.bench` (the benchmark suite).
"""

from .runner import run_chunk, run_specs

__all__ = ["run_chunk", "run_specs"]

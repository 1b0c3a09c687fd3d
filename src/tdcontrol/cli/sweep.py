"""``tdcontrol sweep``: a resumable parameter sweep from a TOML spec
(:mod:`tdcontrol.studies.sweep`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import ParameterError
from ..studies import runner, sweep
from ._common import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    PROG,
    Command,
    default_out,
    emit,
    positive_int,
    say,
    show_progress,
)
from ._options import add_out_option

DEFAULT_CHUNK_SIZE = sweep.DEFAULT_CHUNK_SIZE


def _configure(p: argparse.ArgumentParser) -> None:
    p.description = ("Run a parameter sweep described by a TOML spec (a grid and/or a random "
                    "sample of parameters, times Monte Carlo draws of disturbance, payload and "
                    "noise). Results go to OUT/runs as one Parquet file per chunk of runs; an "
                    "interrupted sweep, rerun with the same spec and output directory, resumes "
                    "where it stopped. Plots go to OUT/plots.")
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep spec (see examples/sweep.toml)")
    add_out_option(p, "output directory (default: tdcontrol-sweep-<spec name> in the current "
                      "directory)", default=None)
    p.add_argument("--chunk-size", type=positive_int, default=None, metavar="N",
                   help="runs per chunk and per Parquet file (default: the spec's chunk_size, "
                        f"else {DEFAULT_CHUNK_SIZE}; a resumed sweep keeps its own)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                       help="run the chunks on this Dask scheduler's workers (default: in "
                            "this process)")
    where.add_argument("--dask-local", type=positive_int, metavar="N", default=None,
                       help="run the chunks on a local Dask cluster of N worker processes")
    p.add_argument("--metric", default=None,
                   help="metric of the plots (default: the spec's [plot] metric, else rmse)")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")



def _run(args) -> int:
    spec = sweep.load_spec(args.spec)
    if (args.metric is not None
            and args.metric not in runner.COMBINED_METRICS + runner.metric_columns(spec.joints)):
        raise ParameterError(f"--metric must be one of {', '.join(runner.COMBINED_METRICS)} or "
                             f"a metric column such as rmse_j1, got {args.metric!r}")
    out = Path(args.out) if args.out else default_out("sweep", spec.name)
    # run_sweep draws wherever it is asked to; the command, like the others, only on a
    # terminal (a log file gets no bar).
    try:
        report = sweep.run_sweep(spec, out, chunk_size=args.chunk_size,
                                 scheduler=args.scheduler, n_workers=args.dask_local,
                                 progress=show_progress(args) and sys.stderr.isatty())
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; rerun the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    plots = [] if args.no_plots else sweep.plot_sweep(out, metric=args.metric or spec.plot_metric)
    say(args, f"sweep {spec.name}: {report.n_runs} runs in {report.n_chunks} chunks "
          f"({report.chunks_skipped} already done); ran {report.runs_run} runs in "
          f"{report.wall_time:.1f} s ({report.runs_per_second:.1f} runs/s)")
    say(args, f"results: {out / 'runs'}")
    if plots:
        say(args, f"plots: {out / 'plots'} ({len(plots)} files)")
    emit(args, {"command": "sweep", "out": out, "name": spec.name, "n_runs": report.n_runs,
                "n_chunks": report.n_chunks, "chunks_skipped": report.chunks_skipped,
                "runs_run": report.runs_run, "wall_time_s": report.wall_time,
                "runs_per_second": report.runs_per_second, "results": out / "runs",
                "plots": plots})
    return EXIT_OK


COMMAND = Command(
    "sweep", "run a resumable parameter sweep from a TOML spec",
    "Run a grid or random sweep over parameters and Monte Carlo seeds, appended chunk by chunk "
    "to a Parquet table so that a rerun resumes; in-process, or on Dask with --scheduler / "
    "--dask-local.", _configure, _run)

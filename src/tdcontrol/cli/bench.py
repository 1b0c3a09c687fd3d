"""``tdcontrol bench``: the benchmark suite (:mod:`tdcontrol.studies.bench`), measured side by
side in one run."""

from __future__ import annotations

import argparse

from ..studies import bench
from ._common import EXIT_OK, Command, emit, progress


def _configure(p: argparse.ArgumentParser) -> None:
    bench.add_arguments(p)


def _run(args) -> int:
    bar = progress(args, unit="sections")
    quiet = args.quiet or args.json  # standard output holds only the JSON document

    def log(text):
        if not quiet:
            bar.note(text)

    try:
        report = bench.run_benchmarks(quick=args.quick, sections=args.only or bench.SECTIONS,
                                      c_source=args.c_source, log=log, progress=bar)
    finally:
        bar.close()
    emit(args, report)
    return EXIT_OK


COMMAND = Command(
    "bench", "benchmark the simulator against a C reference, side by side",
    "Measure tdcontrol's speed in one run: a single simulation against the C reference, the "
    "uncompiled kernels, Controller.step, batches and compilation.", _configure, _run)

"""``python -m tdcontrol.bench``: the benchmark suite (:func:`tdcontrol.studies.bench.main`),
the same sections and report as ``tdcontrol bench``."""

import sys

from .studies.bench import main

if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

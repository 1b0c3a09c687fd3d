"""``python -m tdcontrol.bench``: the benchmark suite, the same as ``tdcontrol bench``
(:mod:`tdcontrol.studies.bench`)."""

import sys

from .cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", *sys.argv[1:]]))

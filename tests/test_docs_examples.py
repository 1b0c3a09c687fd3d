"""Every example of README.md and docs/*.md runs as written.

Each ```python block is a whole program: it runs in a fresh namespace, in a temporary working
directory. A block preceded by ``<!-- requires: robots -->`` (or ``scale``) needs that extra and
is skipped without it. Every shell line that starts with ``tdcontrol`` runs through the command
line in this process, block by block in order, in a temporary directory holding a copy of
``examples/`` (a line may use what an earlier line of its block wrote), made short:
the commands that simulate (``run``, ``reproduce``, ``robustness``) run at most 0.3 s
(``--duration 0.3`` added or a longer one cut; 2 s for tuning); Optuna runs 2
trials of 2 draws, the benchmark runs its quickest section and the sweep spec is a reduced copy
(one random point, two draws, 0.3 s runs); ``design`` runs on the catalogue's Panda for
0.5 s; ``rt-check``, which paces a loop in real time, runs at most 0.5 s. A line naming a
placeholder server
(``tcp://HOST:PORT``) cannot run and is left out, and a line the same as one of an earlier
block runs there, once (:func:`shell_blocks`).
"""

from __future__ import annotations

import importlib.util
import re
import shlex
import shutil
from pathlib import Path

import pytest

from conftest import run_cli

# Subprocesses, figures, C builds or long runs: outside the quick subset (README).
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w*)\s*$")
REQUIRES = re.compile(r"<!--\s*requires:\s*([\w, ]+?)\s*-->")
#: What an extra named in ``<!-- requires: ... -->`` must make importable.
EXTRAS = {"robots": ("mujoco",), "scale": ("optuna", "dask", "pyarrow")}


def code_blocks():
    """``(document, first line of the code, language, code, extras required)`` of every
    fenced block."""
    found = []
    for doc in DOCUMENTS:
        lines = doc.read_text(encoding="utf-8").splitlines()
        i = 0
        while i < len(lines):
            m = FENCE.match(lines[i])
            if not m:
                i += 1
                continue
            start, lang = i + 1, m.group(1)
            j = start
            while not lines[j].startswith("```"):
                j += 1
            before = next((ln for ln in reversed(lines[:i]) if ln.strip()), "")
            req = REQUIRES.search(before)
            extras = tuple(x.strip() for x in req.group(1).split(",")) if req else ()
            # the block's first line, 1-based, as an editor shows it
            found.append((doc.relative_to(ROOT).as_posix(), start + 1, lang,
                          "\n".join(lines[start:j]), extras))
            i = j + 1
    return found


def _skip_without(extras):
    for extra in extras:
        missing = [m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None]
        if missing:
            pytest.skip(f"needs the extra {extra!r} ({', '.join(missing)} missing)")


def _marks(extras):
    return [getattr(pytest.mark, extra) for extra in extras]


PYTHON = [pytest.param(code, extras, id=f"{doc}:{line}", marks=_marks(extras))
          for doc, line, lang, code, extras in code_blocks() if lang == "python"]


def shell_blocks(blocks=None):
    """The ``tdcontrol`` lines of every shell block, a block at a time: a reader runs them in
    order in one directory, so a line may use what an earlier one wrote.

    A line written the same way in an earlier block (the README repeats the commands the
    pages explain) runs there, once: it is left out of the later block unless a later line of
    that block reads what it writes (:func:`_writes`) or it ran there only with an extra it
    does not need here (without it, that block was skipped at or before the line)."""
    out, earlier = [], {}
    for doc, line, lang, code, extras in code_blocks() if blocks is None else blocks:
        if lang not in ("bash", "sh", "console"):
            continue
        commands = [(line + k, text.split("  #")[0].strip())
                    for k, text in enumerate(code.splitlines())]
        commands = [(n, c) for n, c in commands if c.startswith("tdcontrol ")]
        ran_before, needs = [], set(extras)
        for _, c in commands:
            needs |= set(_line_needs(shlex.split(c)[1:]))  # a skip skips the block's rest
            ran_before.append(c in earlier and earlier[c] <= needs)
            earlier.setdefault(c, frozenset(needs))
        kept = []  # from the last line back: whether a line is read depends on those kept after it
        for (n, c), again in zip(reversed(commands), reversed(ran_before), strict=True):
            if not again or any(_writes(c) in later for _, later in kept):
                kept.insert(0, (n, c))
        if kept:
            out.append(pytest.param(kept, extras, id=f"{doc}:{line}", marks=_marks(extras)))
    return out


def _line_needs(argv: list[str]) -> tuple[str, ...]:
    """The extras a line's command needs beyond its block's: Optuna, Dask and pyarrow for
    ``tune`` and ``sweep``, MuJoCo for a robot or ``design``."""
    needs = ("scale",) if argv[0] in ("tune", "sweep") else ()
    if "--robot" in argv or "--robots" in argv or argv[0] == "design":
        needs += ("robots",)
    return needs


def _writes(command: str) -> str:
    """The folder a ``tdcontrol`` line writes into: its ``--out``, else the command's default
    (``tdcontrol-<command>...``, the one scheme of every command)."""
    argv = shlex.split(command)[1:]
    if "--out" in argv[:-1]:
        return argv[argv.index("--out") + 1]
    return f"tdcontrol-{argv[0]}"


SHELL = shell_blocks()


def test_the_documents_have_examples():
    # A change to the fence syntax or to the documents' paths would silently run nothing.
    assert len(PYTHON) >= 10 and sum(len(p.values[0]) for p in SHELL) >= 20
    assert any("README.md" in p.id for p in PYTHON)
    assert any(p.id.startswith("docs/") for p in PYTHON)


def test_a_repeated_line_runs_once_unless_a_later_line_reads_what_it_writes():
    first = ("a.md", 1, "bash", "tdcontrol reproduce --case 1 --out DIR\ntdcontrol run --case 2",
             ())
    again = ("b.md", 5, "bash", "tdcontrol reproduce --case 1 --out DIR\n"
             "tdcontrol run --case 2   # the same\ntdcontrol report DIR", ())
    robots = ("c.md", 9, "bash", "tdcontrol run --case 2", ("robots",))
    rerun = ("d.md", 2, "bash", "tdcontrol run --case 2", ())
    blocks = shell_blocks([first, again, robots, rerun])
    assert [p.id for p in blocks] == ["a.md:1", "b.md:5"]
    # DIR is read by the report: kept; the run is the first block's; the robots block's run
    # and the last block's ran in the first block already (which needed no extra).
    assert blocks[1].values[0] == [(5, "tdcontrol reproduce --case 1 --out DIR"),
                                   (7, "tdcontrol report DIR")]
    # A line first seen in a block that needs an extra runs again where none is needed, and
    # so does one that came after a line needing an extra (a skip there skipped it too).
    later = shell_blocks([robots, rerun])
    assert [p.id for p in later] == ["c.md:9", "d.md:2"]
    after_robot = ("e.md", 1, "bash", "tdcontrol run --robot ur5\ntdcontrol run --case 2", ())
    assert [p.id for p in shell_blocks([after_robot, rerun])] == ["e.md:1", "d.md:2"]


@pytest.mark.parametrize(("code", "extras"), PYTHON)
def test_python_block_runs(code, extras, tmp_path, monkeypatch):
    _skip_without(extras)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "<example>", "exec"), {"__name__": "__main__"})


def _shorten(argv: list[str], cwd: Path) -> list[str]:
    """The line's arguments made quick (see the module docstring)."""
    argv = list(argv)
    command = argv[0]
    if command in ("reproduce", "run", "robustness"):
        if "--duration" in argv:  # a line's own duration, capped as the others are set
            i = argv.index("--duration") + 1
            argv[i] = str(min(float(argv[i]), 0.3))
        else:
            argv += ["--duration", "0.3"]
    if command == "tune" and "--duration" not in argv:
        # Remark 1's chatter test needs a run past the start-up transient.
        argv += ["--duration", "2"]
    for option, value in (("--trials", "2"), ("--mc-runs", "2")):
        if option in argv:
            argv[argv.index(option) + 1] = value
    if command == "design":
        # MODEL in the documents stands for the reader's file: the catalogue's Panda here.
        argv[1] = "panda"
        argv += ["--duration", "0.5", "--samples", "50"]
    if command == "rt-check" and "--duration" in argv:
        # The check paces a real-time loop: its duration is wall-clock time.
        i = argv.index("--duration") + 1
        argv[i] = str(min(float(argv[i]), 0.5))
    if command == "bench" and "--only" not in argv:
        argv += ["--only", "step"]
    if command == "sweep":
        spec = cwd / argv[1]
        text = spec.read_text(encoding="utf-8")
        text = re.sub(r"(?m)^samples = \d+", "samples = 1", text)
        text = re.sub(r"(?m)^runs = \d+", "runs = 2", text)
        text = re.sub(r"(?m)^duration = [\d.]+", "duration = 0.3", text)
        text = re.sub(r"(?m)^eta = \[.*\]", "eta = [5.0, 20.0]", text)
        text = re.sub(r"(?m)^K_max = \[.*\]", "K_max = [10.0]", text)
        spec.write_text(text, encoding="utf-8")
    return argv


@pytest.mark.slow
@pytest.mark.parametrize(("commands", "extras"), SHELL)
def test_shell_lines_run(commands, extras, tmp_path, monkeypatch):
    _skip_without(extras)
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    ran = 0
    for line, command in commands:
        argv = shlex.split(command)[1:]
        if any(a.startswith("tcp://HOST") for a in argv):
            continue  # a placeholder scheduler address: nothing to connect to
        _skip_without(_line_needs(argv))
        status, out, err = run_cli(_shorten(argv, tmp_path))
        assert status == 0, f"line {line}: {command!r} exited {status}: {err.strip()[-800:]}"
        ran += 1
    assert ran

"""Atomic writes and their leftovers: a writer killed between creating its temporary file and
renaming it leaves a hidden ``.tmp`` file; the next writer of the same file removes it."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from tdcontrol import _atomic


def dead_pid():
    """The id of a process that has just exited."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_write_replaces_the_file_and_leaves_nothing_else(tmp_path):
    target = tmp_path / "metrics.csv"
    _atomic.write_text(target, "a\n")
    _atomic.write_text(target, "b\n")
    assert target.read_text() == "b\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.csv"]


def test_temporaries_of_dead_writers_are_removed_by_the_next_write(tmp_path):
    target = tmp_path / "metrics.csv"
    stale = tmp_path / f".metrics.csv.{dead_pid()}.0123abcd.tmp"
    stale.write_text("half")
    alive = tmp_path / f".metrics.csv.{os.getppid()}.89abcdef.tmp"  # a live process's
    alive.write_text("in progress")
    other = tmp_path / f".other.csv.{dead_pid()}.0123abcd.tmp"  # another file's
    other.write_text("half")
    _atomic.write_text(target, "done\n")
    assert not stale.exists()
    assert alive.exists() and other.exists()
    assert target.read_text() == "done\n"


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_writer_killed_mid_write_leaves_no_temporary_after_the_rerun(tmp_path, sig):
    target = tmp_path / "figure.png"
    code = textwrap.dedent(f"""
        import sys, time
        from tdcontrol import _atomic
        with _atomic.atomic_path({str(target)!r}) as tmp:
            tmp.write_bytes(b"partial")
            print("writing", flush=True)
            time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "writing\n"
    proc.send_signal(sig)
    proc.wait(timeout=30)
    left = [p.name for p in tmp_path.iterdir()]
    assert len(left) == 1 and left[0].endswith(".tmp") and not target.exists()
    _atomic.write_bytes(target, b"complete")
    assert [p.name for p in tmp_path.iterdir()] == ["figure.png"]
    assert target.read_bytes() == b"complete"


def hidden_temporaries(root):
    return sorted(p.relative_to(root) for p in root.rglob(".*.tmp"))


@pytest.mark.slow
def test_sigterm_during_reproduce_exits_143_and_leaves_no_temporary(tmp_path):
    """SIGTERM unwinds the command like Ctrl-C: the write in progress removes its temporary
    file, the status is 143, and a rerun completes the directory."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "tdcontrol", "reproduce", "--out", str(out), "--case", "1",
           "--duration", "0.5", "--controllers", "antsm", "tdc", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    while not list(out.rglob("*.npz")) and proc.poll() is None:
        time.sleep(0.01)
    assert proc.poll() is None, "reproduce ended before it could be terminated"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "tdcontrol: terminated"
    assert hidden_temporaries(out) == []
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert hidden_temporaries(out) == []
    assert (out / "report.md").is_file() and (out / "metrics.csv").is_file()

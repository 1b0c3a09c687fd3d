"""One progress display for every long command: a line with a bar, the count, the rate and the
time left, redrawn in place on a terminal and printed every few seconds elsewhere."""

from __future__ import annotations

import math
import sys
import time
import weakref

__all__ = ["ProgressBar", "COMPILING", "compiling", "listening"]

#: What the display says while numba builds the compiled kernels (an empty cache).
COMPILING = "compiling the simulation kernels, once per install: about {seconds} s"
# The bar that draws now (the last one enabled or drawn), told when compiled code is built.
_current = None


def listening() -> bool:
    """Whether a progress display is drawing now (a compiled-code notice would be shown)."""
    bar = _current() if _current is not None else None
    return bar is not None and bar.enabled


def compiling(seconds: float) -> bool:
    """Tell the progress display that drawing now that compiled code is being built, for
    about ``seconds``: it says so (:data:`COMPILING`) until its next step. Returns whether a
    display was told."""
    bar = _current() if _current is not None else None
    if bar is None or not bar.enabled:
        return False
    bar.compiling(seconds)
    return True

#: Phase names as shown (the callers' phases: a paper study simulates, robots run, files
#: write, a tuning procedure tunes).
_PHASES = {"simulate": "simulating", "robots": "robots", "write": "writing",
           "tune": "tuning"}


class ProgressBar:
    """``bar(phase, done, total, label)`` after each step of a long job.

    Args:
        stream: where to draw (default standard error).
        enabled: draw at all; with ``tty_only`` also only when ``stream`` is a terminal.
        unit: what is counted, for the rate (``"runs"``).
        tty_only: stay silent when ``stream`` is not a terminal (a log file gets no bar).
    """

    width = 24

    def __init__(self, stream=None, *, enabled: bool = True, unit: str = "runs",
                 tty_only: bool = True):
        self.stream = sys.stderr if stream is None else stream
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.enabled = enabled and (self.tty or not tty_only)
        self.unit = unit
        self._phase = None
        self._t0 = self._start_done = 0
        self._last = -math.inf
        self._open = False  # a terminal line drawn without its newline yet
        self._line = ""  # the terminal line last drawn, to redraw it after a note
        self._head = ""  # the phase, bar and count last drawn
        self._compiled = False  # a compiling notice is shown: the next step restarts the rate
        if self.enabled:
            self._listen()

    def _listen(self) -> None:
        global _current
        _current = weakref.ref(self)

    def __call__(self, phase: str, done: int, total: int, label: str = "") -> None:
        if not self.enabled or total <= 0:
            return
        self._listen()
        now = time.perf_counter()
        if phase != self._phase:  # a new phase restarts the clock of its rate
            self._phase, self._t0, self._start_done = phase, now, done
        finished = done >= total
        if self._compiled:  # the compilation is over: it counts in no rate
            self._compiled = False
            self._last = -math.inf
            if not finished:
                self._t0, self._start_done = now, done
        if not finished and now - self._last < (0.2 if self.tty else 5.0):
            return
        self._last = now
        elapsed = now - self._t0
        rate = (done - self._start_done) / elapsed if elapsed > 0 else 0.0
        left = (total - done) / rate if rate > 0 else math.inf
        eta = "--:--" if not math.isfinite(left) else time.strftime("%M:%S", time.gmtime(left))
        filled = round(self.width * done / total)
        self._head = (f"{_PHASES.get(phase, phase):<11}"
                      f"[{'#' * filled}{'.' * (self.width - filled)}] {done:>3}/{total:<3}")
        text = f"{self._head} {rate:5.1f} {self.unit}/s  left {eta}  {label}"
        if self.tty:
            self._line = "\r" + text.ljust(100)[:110]
            self.stream.write(self._line + ("\n" if finished else ""))
            self._open = not finished
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def compiling(self, seconds: float) -> None:
        """Say that compiled code is being built, for about ``seconds`` (:data:`COMPILING`):
        on a terminal in place of the rate and the time left, until the next step (whose
        rate then leaves the compilation out); elsewhere as a line of its own."""
        if not self.enabled:
            return
        text = COMPILING.format(seconds=max(1, round(seconds)))
        self._compiled = True
        if self.tty:
            line = f"{self._head}  {text}"
            self._line = "\r" + (line if len(line) <= 110 else text).ljust(110)
            self.stream.write(self._line)
            self._open = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def note(self, text: str, stream=None) -> None:
        """Print one line of text (on ``stream``, default standard output) while a bar may be
        open on the same terminal: the bar's line is blanked first and drawn again below the
        text, so that the two never share a line."""
        out = sys.stdout if stream is None else stream
        if self._open:
            self.stream.write("\r" + " " * 110 + "\r")
            self.stream.flush()
        print(text, file=out, flush=True)
        if self._open:
            self.stream.write(self._line)
            self.stream.flush()

    def close(self) -> None:
        """End a line left open on a terminal (a job stopped before its last step)."""
        global _current
        if _current is not None and _current() is self:
            _current = None
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False

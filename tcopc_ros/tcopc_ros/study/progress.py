"""The study's progress bar on stderr: runs done, runs/s and time left.

On a terminal the line is redrawn in place; otherwise (a log file, CI) one line
is written per 10 % so logs stay short.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["RunProgress"]

_WIDTH = 28


class RunProgress:
    """Counts finished runs against a total and renders them as a bar.

    Parameters
    ----------
    label : str
        Leading text (the program and the study name).
    total : int
        Runs (rows) the study will produce.
    stream : text stream
        Where to write (stderr).
    """

    def __init__(self, label: str, total: int, stream: TextIO | None = None) -> None:
        self.label = label
        self.total = max(1, total)
        self.done = 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.monotonic()
        self._last_tenth = -1

    def advance(self, runs: int) -> None:
        """Record ``runs`` more finished runs and redraw."""
        self.done = min(self.total, self.done + runs)
        elapsed = time.monotonic() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        frac = self.done / self.total
        filled = int(round(frac * _WIDTH))
        bar = "#" * filled + "-" * (_WIDTH - filled)
        eta = f"{left:5.0f} s left" if left == left else "   ? s left"
        text = (f"{self.label} [{bar}] {self.done}/{self.total} runs, {rate:6.1f} runs/s, "
                f"{eta}")
        if self.tty:
            self.stream.write("\r" + text + ("\n" if self.done >= self.total else ""))
            self.stream.flush()
            return
        tenth = int(frac * 10)
        if tenth != self._last_tenth:
            self._last_tenth = tenth
            self.stream.write(text + f" ({elapsed:.1f} s)\n")
            self.stream.flush()

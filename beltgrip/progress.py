"""A progress line for long runs: done/total, rate, ETA; redrawn in place on a terminal,
a plain line every few seconds otherwise (logs, CI)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    def __init__(self, total: int, label: str = "", out: TextIO = sys.stderr) -> None:
        self.total, self.label, self.out = total, label, out
        self.done = 0
        self.t0 = time.monotonic()
        self._last = 0.0
        self.tty = out.isatty()

    def advance(self, n: int = 1, note: str = "") -> None:
        self.done += n
        now = time.monotonic()
        if self.tty or now - self._last >= 5.0 or self.done == self.total:
            self._last = now
            self._draw(note)

    def _draw(self, note: str) -> None:
        el = time.monotonic() - self.t0
        rate = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        width = 24
        fill = int(width * self.done / self.total) if self.total else width
        bar = "#" * fill + "-" * (width - fill)
        line = (
            f"{self.label} [{bar}] {self.done}/{self.total} {rate * 60:.1f}/min "
            f"ETA {_hms(eta)} {note}"
        )
        if self.tty:
            self.out.write("\r" + line[:160].ljust(160))
            if self.done == self.total:
                self.out.write("\n")
        else:
            self.out.write(line + "\n")
        self.out.flush()


def _hms(s: float) -> str:
    if s != s or s == float("inf"):
        return "--:--"
    s = int(s)
    if s >= 3600:
        return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"
    return f"{s // 60:02d}:{s % 60:02d}"

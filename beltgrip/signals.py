"""Stop signals (SIGINT, SIGTERM) caught without a lock.

A Python signal handler runs in the main thread between two bytecodes, possibly while
that thread holds a lock: the one inside a `threading.Event` while it is in `wait()` or
`set()`, or an output stream's. A handler that takes such a lock again (`event.set()`,
`print()`) then blocks forever on its own thread. That is how a launcher was still
running 20 s after SIGINT in CI: its handler called `Event.set()` while its main loop sat
in `Event.wait(0.05)`. So the handler here only stores the signal number; whoever waits
polls `received` (the launcher's and the emulator's main loops, the node runtime's
watcher thread, which then sets the node's `stopping` event from a thread of its own).
"""

from __future__ import annotations

import signal
from types import FrameType
from typing import Any


class StopSignals:
    """`received`: the number of the last stop signal caught, 0 before any."""

    def __init__(self, signums: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> None:
        self.signums = signums
        self.received = 0
        self._old: dict[int, Any] = {}

    def install(self) -> StopSignals:
        """Catch the signals (main thread only, as Python requires)."""
        for s in self.signums:
            self._old[s] = signal.signal(s, self._on_signal)
        return self

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.received = signum  # one store, no lock: see the module docstring

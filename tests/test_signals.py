"""Stop signals are caught without taking a lock (beltgrip.signals).

A handler runs in the main thread between two bytecodes, and can land while that thread
holds the lock inside a threading.Event (in `wait()`, as the launcher's main loop always
is). The old handlers called `Event.set()`, which takes that lock again: a deadlock. Here
the signal is delivered to this very thread while it holds an Event's lock; the handler
must still run to completion, and the signal be seen once the lock is released."""

from __future__ import annotations

import os
import signal
import threading
import time

from beltgrip.signals import StopSignals


def test_a_stop_signal_is_caught_while_the_main_thread_holds_an_events_lock() -> None:
    ev = threading.Event()
    signals = StopSignals().install()
    try:
        with ev._cond:  # where Event.wait() and Event.set() hold it
            os.kill(os.getpid(), signal.SIGINT)
            deadline = time.monotonic() + 5.0
            while not signals.received and time.monotonic() < deadline:
                time.sleep(0.01)  # the handler runs here, in this thread, lock held
        assert signals.received == signal.SIGINT
        ev.set()  # and the event is still usable afterwards
        assert ev.wait(0)
    finally:
        signals.restore()


def test_restore_puts_back_the_previous_handlers() -> None:
    before = signal.getsignal(signal.SIGTERM)
    signals = StopSignals().install()
    assert signal.getsignal(signal.SIGTERM) != before
    signals.restore()
    assert signal.getsignal(signal.SIGTERM) == before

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

import zenoh
from helpers import endpoint, free_port

from beltgrip.bus.runtime import BusConfig, NodeContext, _stop_on_signal, zenoh_config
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


def test_a_node_stops_on_a_signal_that_lands_while_it_holds_its_stopping_lock() -> None:
    """The node runtime's path: handler -> flag -> watcher thread -> ctx.stopping. The
    signal lands while the main thread holds ctx.stopping's own lock (as inside
    `ctx.stopping.wait()`, where nodes' main loops sit); the old handler, which called
    `ctx.stopping.set()` itself, blocked there for good."""
    bus = BusConfig(mode="peer", listen=(endpoint(free_port()),))
    session = zenoh.open(zenoh_config(bus))
    ctx = NodeContext("sig-test", session, "", None, None)
    signals = StopSignals().install()
    try:
        threading.Thread(target=_stop_on_signal, args=(ctx, signals), daemon=True).start()
        with ctx.stopping._cond:
            os.kill(os.getpid(), signal.SIGINT)
            deadline = time.monotonic() + 5.0
            while not signals.received and time.monotonic() < deadline:
                time.sleep(0.01)
        assert signals.received == signal.SIGINT
        assert ctx.stopping.wait(5.0)  # set by the watcher once the lock is free
    finally:
        signals.restore()
        ctx.close()
        session.close()

"""A free loopback port: the bus of a run of its own (a bench, a trial, a regression
replay, a test), so that two runs, or a run beside a pipeline on the default port, never
meet."""

from __future__ import annotations

import socket


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now (the OS's pick; another
    process may still take it before it is bound again, a window of milliseconds)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]

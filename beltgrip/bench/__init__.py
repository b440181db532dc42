"""Benchmarks: scripts that measure and print figures (see `beltgrip bench`)."""

from __future__ import annotations

import os


def pin_to_one_core() -> bool:
    """Pin this thread (and threads it starts later) to the first core it may use, so a
    figure "on one core" is one; False where the OS does not allow it."""
    if not hasattr(os, "sched_setaffinity"):
        return False
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except OSError:
        return False
    return True

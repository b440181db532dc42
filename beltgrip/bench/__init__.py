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


def cpu_model() -> str:
    """The CPU as /proc/cpuinfo describes it (model name, family/model, clock): figures
    per core compare only on one CPU (the same code ran 1.6-2x slower on another machine
    of the same kind). Under a hypervisor the model name can be as vague as "AMD EPYC"."""
    info: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if not line.strip():
                    break  # the first processor is enough
                key, _, value = line.partition(":")
                info[key.strip()] = value.strip()
    except OSError:
        import platform

        return platform.processor() or platform.machine()
    return (
        f"{info.get('model name', '?')} (family {info.get('cpu family', '?')} model "
        f"{info.get('model', '?')}, {info.get('cpu MHz', '?')} MHz)"
    )

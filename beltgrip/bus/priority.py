"""The CPU priority of the nodes that must never slow the loop (the recorder, the live
view): the idle scheduling class while they run, the normal one for their start and
their stop.

Idle rather than nice 19: a normal thread that wakes preempts a SCHED_IDLE one at once,
where a nice-19 one may keep its slice. Either holds only against threads of the same
session: Linux shares the CPU out between sessions first (autogroups), so the launcher
keeps every node in the launcher's session (beltgrip/launch.py).

The price: a CPU kept busy by other work of the same session leaves an idle-class node
no time at all, not even to stop. The launcher therefore puts such a node back in the
normal class before it asks it to stop (`normal_priority`): by then everything it
records has stopped, and it only drains its queue and closes its file. Seen before:
`beltgrip demo --realtime` with two busy loops in its session, the recorder killed after
the stop's grace period, and no recording at all. Its start is the same: a recorder that
began in the idle class was still importing when the sources it records had sent their
first frames (a pipeline's source waiting 2 s, two cores kept busy: the recording missed
every frame), and frames before its subscription are seen by nobody. So such a node
starts in the normal class and enters the idle one, every thread of it, once it has
subscribed (`idle_priority`, NodeContext.ready).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def lower_priority() -> None:
    """This thread to the idle scheduling class (Linux SCHED_IDLE), or to nice 19 where
    there is none; the threads it starts afterwards (Zenoh's, the node's) inherit it. A
    failure is logged, not fatal: the node still runs."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        return
    except (AttributeError, OSError):
        pass
    try:
        os.nice(19 - os.nice(0))
    except (AttributeError, OSError) as exc:
        print(f"cpu priority not lowered: {exc}", file=sys.stderr, flush=True)


def scheduling_class() -> str:
    """This thread's scheduling class in a word ("idle", "normal", else the policy's
    number): what a background node says as it stops, so that its log shows whether it
    was put back in the normal class first (`normal_priority`, the launcher's)."""
    try:
        policy = os.sched_getscheduler(0)
    except (AttributeError, OSError):
        return "unknown"
    return {os.SCHED_IDLE: "idle", os.SCHED_OTHER: "normal"}.get(policy, str(policy))


def normal_priority(pid: int) -> list[str]:
    """Every thread of process `pid` back in the normal scheduling class (SCHED_OTHER);
    the problems, one line each (none: done). A thread that exits meanwhile is no
    problem. Where the idle class was not available (lower_priority's nice 19), nothing
    is done: lowering a nice value back needs privileges a node does not have."""
    return _move_threads(pid, "SCHED_IDLE", "SCHED_OTHER")


def idle_priority(pid: int) -> list[str]:
    """Every thread of process `pid` that is in the normal class into the idle one
    (SCHED_IDLE): Zenoh's and the node's threads started before it, where
    lower_priority reaches only the threads started after it; the problems, one line
    each. The threads they start afterwards inherit the class."""
    return _move_threads(pid, "SCHED_OTHER", "SCHED_IDLE")


def _move_threads(pid: int, frm: str, to: str) -> list[str]:
    """Every thread of `pid` in class `frm` into class `to` (os.SCHED_* names)."""
    problems: list[str] = []
    policy_from, policy_to = getattr(os, frm, None), getattr(os, to, None)
    if policy_from is None or policy_to is None:
        return [f"no {frm} or {to} scheduling class here"]
    try:
        tids = [int(t) for t in os.listdir(Path("/proc") / str(pid) / "task")]
    except OSError as exc:
        return [f"threads of {pid} not listed: {exc}"]
    for tid in tids:
        try:
            if os.sched_getscheduler(tid) == policy_from:
                os.sched_setscheduler(tid, policy_to, os.sched_param(0))
        except ProcessLookupError:
            continue
        except OSError as exc:
            problems.append(f"thread {tid} of {pid} left in its class: {exc}")
    return problems

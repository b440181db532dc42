"""The one rule for which HandCommand is in force (beltgrip.validity), shared by the
motor bridge and the real-time simulator: pure functions, driven with made-up times."""

from __future__ import annotations

import pytest

from beltgrip.schemas.messages import LR, HandCommand, Header
from beltgrip.validity import CommandLatch

MS = 1_000_000
TIMEOUT = 100 * MS


def cmd(seq: int, stamp_ns: int, deadline_ns: int, belt: float = 1.0) -> HandCommand:
    return HandCommand(Header(seq, stamp_ns), LR(0.0, 0.0), LR(-belt, belt), deadline_ns)


def test_the_newest_received_is_in_force_whatever_its_seq() -> None:
    """A forged seq 2^62 must not outrank the honest commands that follow it."""
    latch = CommandLatch(TIMEOUT)
    forged = cmd(2**62, 1000 * MS, 2**62, belt=9.0)
    assert latch.submit(forged, 1000 * MS) is None
    honest = cmd(40, 1010 * MS, 1110 * MS)
    assert latch.submit(honest, 1012 * MS) is None
    assert latch.in_force(1020 * MS) is honest


def test_a_command_lapses_one_timeout_after_it_arrived_whatever_its_deadline() -> None:
    latch = CommandLatch(TIMEOUT)
    forged = cmd(2**62, 1000 * MS, 2**62)
    latch.submit(forged, 1000 * MS)
    assert latch.in_force(1000 * MS + TIMEOUT) is forged
    assert latch.in_force(1000 * MS + TIMEOUT + 1) is None


def test_a_command_lapses_at_its_deadline_when_stamps_share_the_clock() -> None:
    c = cmd(1, 1000 * MS, 1030 * MS)
    on_clock, off_clock = CommandLatch(TIMEOUT), CommandLatch(TIMEOUT, check_deadline=False)
    for latch in (on_clock, off_clock):
        latch.submit(c, 1000 * MS)
    assert on_clock.in_force(1031 * MS) is None
    assert off_clock.in_force(1031 * MS) is c  # only the arrival timeout applies


def test_a_refused_command_leaves_the_one_in_force() -> None:
    latch = CommandLatch(TIMEOUT)
    good = cmd(1, 1000 * MS, 1100 * MS)
    latch.submit(good, 1000 * MS)
    future = cmd(2, 2**62, 2**62)
    problem = latch.submit(future, 1001 * MS)
    assert problem is not None and "in the future" in problem
    assert latch.submit(cmd(3, 1000 * MS, 0), 1001 * MS) == (
        "deadline_ns must be a positive integer, got 0"
    )
    assert latch.submit("not a command", 1001 * MS) == "not a HandCommand: str"
    assert latch.in_force(1002 * MS) is good


def test_nothing_is_in_force_before_the_first_command() -> None:
    assert CommandLatch(TIMEOUT).in_force(0) is None
    with pytest.raises(ValueError, match="arrival timeout"):
        CommandLatch(0)

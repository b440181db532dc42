"""The recorder's CPU share (recording/cpu_share.py): a token bucket over process CPU."""

from __future__ import annotations

import pytest

from beltgrip.recording.cpu_share import CpuShare


class Clocks:
    """Process CPU and wall seconds that the test moves by hand."""

    def __init__(self) -> None:
        self.cpu = 0.0
        self.wall = 0.0

    def share(self, share: float, burst_s: float = 1.0) -> CpuShare:
        return CpuShare(share, burst_s, cpu=lambda: self.cpu, wall=lambda: self.wall)

    def run(self, wall_s: float, cpu_s: float) -> None:
        self.wall += wall_s
        self.cpu += cpu_s


def test_within_the_share_allows_and_over_it_refuses() -> None:
    c = Clocks()
    s = c.share(0.3)
    assert not s.allows()  # nothing saved up at the start: nothing earned yet
    c.run(1.0, 0.2)  # 20 % of a core
    assert s.allows()
    c.run(1.0, 0.5)  # 50 %: the 0.1 s saved is gone, and 0.1 s more
    assert not s.allows()
    c.run(1.0, 0.1)  # 10 %: earns back 0.2 s, pays the 0.1 s debt
    assert s.allows()


def test_what_is_saved_up_and_owed_is_bounded_by_the_burst() -> None:
    c = Clocks()
    s = c.share(0.3, burst_s=1.0)
    c.run(100.0, 0.0)  # a long idle spell saves at most 0.3 s
    assert s.allows()
    c.run(0.0, 0.31)
    assert not s.allows()

    c.run(100.0, 100.0)  # a long overrun owes at most 0.3 s
    assert not s.allows()
    c.run(2.1, 0.0)  # 0.63 s earned: the 0.3 s debt paid, 0.3 s saved again (capped)
    assert s.allows()


def test_the_share_never_averages_above_itself() -> None:
    """A recorder that compresses whenever it is allowed, at 60 % of a core when it
    compresses and 15 % when it stores, averages the share over a long run."""
    c = Clocks()
    s = c.share(0.3)
    for _ in range(10_000):
        c.run(0.01, 0.006 if s.allows() else 0.0015)
    assert c.cpu / c.wall == pytest.approx(0.3, abs=0.01)


@pytest.mark.parametrize("share", [0.0, -0.1, float("nan"), float("inf")])
def test_a_share_that_is_not_positive_is_refused(share: float) -> None:
    with pytest.raises(ValueError, match="cpu share must be > 0"):
        CpuShare(share)

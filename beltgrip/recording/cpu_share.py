"""The recorder's share of a core: a token bucket over its process's CPU time.

Why: on two cores no live compression of 90 fps colour + depth fits in the recorder's
share (issue 20: 30 % of a core; zstd 1 took 40-80 % here, storing 14-19 %,
docs/benchmarks.md). So the recorder compresses a chunk only while its CPU since the
start stays within the share, and stores the chunk as it is otherwise: on a machine with
the CPU to spare every chunk is compressed, on a small one as many as the share allows,
and `beltgrip compress` finishes the file once the session is over.

The bucket counts every thread of the process (`time.process_time`): the bus's receive
threads that copy the frames in, the writer's copying and its compression. Storing costs
CPU too; when that alone is over the share, nothing is compressed, and the share is still
exceeded by what recording costs at all (the bench reports it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


def check_share(share: float) -> None:
    """ValueError naming the value unless it is a finite fraction of a core above 0 (an
    infinite share would make the bucket's arithmetic NaN, and compression stop)."""
    if not (share > 0 and math.isfinite(share)):
        raise ValueError(f"cpu share must be > 0 and finite (a fraction of one core), got {share}")


class CpuShare:
    """`allows()` says whether the process is within `share` of one core since it was
    made. At most `burst_s` seconds of the share are saved up (so a short spike of work,
    a split file, does not switch compression off, and a long quiet spell does not pay
    for a long busy one), and the debt is at most as much (so an overrun long ago does
    not keep it off for the rest of the session). It starts with nothing saved, so a
    short recording is within the share too.

    `cpu` and `wall` are the clocks (process CPU seconds, monotonic seconds); tests give
    their own."""

    def __init__(
        self,
        share: float,
        burst_s: float = 1.0,
        cpu: Callable[[], float] = time.process_time,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        check_share(share)
        if not burst_s > 0:
            raise ValueError(f"burst_s must be > 0, got {burst_s}")
        self.share = share
        self._cap = share * burst_s
        self._cpu, self._wall = cpu, wall
        self._last_cpu, self._last_wall = cpu(), wall()
        self._tokens = 0.0

    def allows(self) -> bool:
        """True while the CPU spent, less `share` of the wall time passed, is within the
        saved-up burst."""
        cpu, wall = self._cpu(), self._wall()
        earned = self.share * max(0.0, wall - self._last_wall)
        spent = max(0.0, cpu - self._last_cpu)
        self._last_cpu, self._last_wall = cpu, wall
        self._tokens = min(self._cap, max(-self._cap, self._tokens + earned - spent))
        return self._tokens > 0

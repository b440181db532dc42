"""The nearest-rank percentile the benches and `beltgrip info` report latencies with.

Nearest rank, not interpolation: the figure is a sample that was measured (the 95th of
100 latencies is the 96th smallest), so a p95 never reads between two frames that exist.
"""

from __future__ import annotations

from collections.abc import Iterable


def nearest_rank(xs: Iterable[float], q: float, digits: int) -> float | None:
    """The q-quantile (0 <= q <= 1) of `xs` by nearest rank, rounded to `digits`; None
    when there is no sample (shown as missing, never as a number)."""
    s = sorted(xs)
    if not s:
        return None
    return round(s[min(len(s) - 1, int(q * len(s)))], digits)

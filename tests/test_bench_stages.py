"""The stage breakdown of the e2e bench (beltgrip/bench/stages.py), on instants made up
so that each stage's length is known."""

from __future__ import annotations

import json
from pathlib import Path

from beltgrip.bench import stages


def _instants(seq: int, lengths_ms: list[float], t0_ns: int = 10**18) -> stages.Instants:
    """The instants of one frame whose stages last `lengths_ms`, in STAGES' order."""
    out: stages.Instants = {}
    t = t0_ns
    for (_, start, end), ms in zip(stages.STAGES, lengths_ms, strict=True):
        out.setdefault((start[0], start[1], seq, start[2]), t)
        t += int(ms * 1e6)
        out[(end[0], end[1], seq, end[2])] = t
    return out


def test_stages_add_up_to_the_whole_path_and_incomplete_frames_are_counted() -> None:
    n = len(stages.STAGES)
    a = _instants(1, [0.1] * n)
    b = _instants(2, [0.1] * (n - 1) + [1.1])  # slow last hop
    c = _instants(3, [0.1] * n)
    del c[("perception", "camera.color", 3, "dequeued")]  # superseded at perception
    got = stages.breakdown({**a, **b, **c}, [1, 2, 3, 4])
    assert got["frames"] == 2 and got["incomplete"] == 2
    assert got["stages"]["to_motor_side"]["mean_ms"] == 0.6
    assert got["stages"]["perception"]["p50_ms"] == 0.1
    assert got["whole_path"]["mean_ms"] == round((0.1 * n + 0.1 * (n - 1) + 1.1) / 2, 3)


def test_traces_are_read_by_role_and_the_first_instant_counts(tmp_path: Path) -> None:
    (tmp_path / "perception.trace.json").write_text(
        json.dumps(
            {
                "node": "perception",
                "events": [
                    ["camera.color", 5, "arrived", 100],
                    ["camera.color", 5, "arrived", 200],  # a second delivery: ignored
                ],
            }
        )
    )
    got = stages.read_traces(tmp_path, {"perception": "perception", "camera": "absent"})
    assert got == {("perception", "camera.color", 5, "arrived"): 100}

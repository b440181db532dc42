"""The real-time simulators' timing (beltgrip.sim.realtime): the figures a node's status
carries and the sentence the node logs and `beltgrip info` prints."""

from __future__ import annotations

from beltgrip.sim.realtime import WorldTiming, real_time_factor


def test_the_real_time_factor_is_simulated_over_wall_time_and_undefined_at_the_start() -> None:
    assert real_time_factor(2.0, 4.0) == 0.5
    assert real_time_factor(0.0, 1.0) is None and real_time_factor(1.0, 0.0) is None


def test_only_a_node_with_a_real_time_factor_is_a_real_time_world() -> None:
    assert WorldTiming.of_status({"late_frames": 3}, {}) is None  # lock-step, or not a sim
    w = WorldTiming.of_status({"published:sim.truth": 10}, {"real_time_factor": 1.0})
    assert w == WorldTiming(10, 0, 0, 0.0, 1.0) and w.kept_real_time


def test_a_late_frame_or_a_slip_is_falling_behind_and_says_what_it_costs() -> None:
    late = WorldTiming(100, 2, 0, 0.0, 0.999)
    assert not late.kept_real_time
    assert late.text().startswith(
        "the simulated world fell behind real time: 2 of 100 frames more than a period late "
        "(real-time factor 0.999)"
    )
    assert "the run's latencies include that lateness" in late.text()
    slipped = WorldTiming(100, 0, 4, 0.0123, 0.98)  # slowed, no frame late beyond a period
    assert not slipped.kept_real_time
    assert slipped.text().startswith(
        "the simulated world fell behind real time: slowed 0.01 s in 4 slips (real-time"
    )
    both = WorldTiming(100, 3, 4, 0.0123, 0.98).text()
    assert "3 of 100 frames more than a period late, slowed 0.01 s in 4 slips (" in both
    kept = WorldTiming(100, 0, 0, 0.0, 1.0)
    assert kept.text() == "the simulated world kept real time (100 frames, real-time factor 1.000)"

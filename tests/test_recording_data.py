"""Messages for the recording tests (small, deterministic); no tests of its own."""

from __future__ import annotations

from beltgrip.schemas import topics
from beltgrip.schemas.codec import encode
from beltgrip.schemas.messages import LR, HandCommand, HandState, Header, Image


def hand_state(seq: int) -> bytes:
    return encode(
        HandState(
            header=Header(seq=seq, stamp_ns=1_000_000 * seq + 7),
            finger_pos_mm=LR(-10.0 - seq, 10.0 + seq),
            finger_vel_mm_s=LR(0.5, -0.5),
            belt_pos_mm=LR(0.0, 0.1 * seq),
            belt_vel_mm_s=LR(-1.0, 1.0),
            current_ma=[1.0, 2.0, 3.0, 4.0],
            hw_error=[0, 0, 0, 0],
            torque_enabled=True,
        )
    )


def image(seq: int, w: int = 16, h: int = 8) -> bytes:
    data = bytes((seq * 7 + i) % 256 for i in range(w * h * 3))
    return encode(
        Image(
            header=Header(seq=seq, stamp_ns=1_000_000 * seq, frame_id="cam"),
            width=w,
            height=h,
            encoding="bgr8",
            step=w * 3,
            data=data,
        )
    )


def command(seq: int) -> bytes:
    return encode(
        HandCommand(
            header=Header(seq=seq, stamp_ns=1_000_000 * seq),
            finger_vel_mm_s=LR(0.1, -0.1),
            belt_vel_mm_s=LR(-2.0, 2.0),
            deadline_ns=1_000_000 * seq + 100_000_000,
            method="proposed",
            phase="rotating",
        )
    )


def session(n: int, ns: str = topics.DEFAULT_NAMESPACE) -> list[tuple[str, bytes, int]]:
    """(key, bytes, log_time_ns) of an interleaved session of n frames."""
    out = []
    t0 = 1_700_000_000_000_000_000
    for i in range(n):
        t = t0 + i * 10_000_000
        out.append((topics.key("hand.state", ns), hand_state(i), t))
        out.append((topics.key("camera.color", ns), image(i), t + 1_000_000))
        out.append((topics.key("control.command", ns), command(i), t + 5_000_000))
    return out

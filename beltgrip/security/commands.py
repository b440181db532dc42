"""Admission of motor commands by time: a command stamped in the future is refused.

The motor bridge already refuses malformed commands (non-finite values, no deadline),
clamps out-of-range ones and holds once a command is past its deadline or older than the
hand file's command timeout (beltgrip.dynamixel.safety). What that leaves open is a command
*from the future*: its header claims to answer a frame captured after now, so its deadline
is far ahead too, and the bridge would obey it. No honest controller can produce one (a
command copies the header of the frame it answers, and that frame was captured before
the command was computed); it comes from a clock that jumped, a replayed or forged
message, or a bug. Such a command must never reach the motors.
"""

from __future__ import annotations

from beltgrip.schemas.messages import HandCommand


def future_problem(cmd: HandCommand, now_ns: int, tolerance_ns: int) -> str | None:
    """Why `cmd` must be refused because it is stamped in the future, or None.

    `now_ns` is the bridge's clock, on the time base of the stamps (the camera's frames are
    stamped on the robot's wall clock, which the bridge reads); `tolerance_ns` is how far
    ahead a stamp may be and still be believed. The bridge uses its command timeout
    (100 ms): far above clock-mapping noise on one machine, and a command that far ahead
    would otherwise stay in force for a whole timeout. Only meaningful where stamps and
    `now_ns` share a clock (MotorBridge.check_deadline)."""
    ahead = cmd.header.stamp_ns - now_ns
    if ahead > tolerance_ns:
        return (
            f"stamped {ahead / 1e6:.1f} ms in the future (more than {tolerance_ns / 1e6:.0f} ms "
            "ahead of this machine's clock): refused"
        )
    return None

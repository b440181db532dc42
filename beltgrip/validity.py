"""When a HandCommand may move the hand: one rule for every consumer of control.command.

The motor bridge (beltgrip.dynamixel.bridge) and the real-time simulator (nodes/sim.py)
both obey it, so a command the robot would refuse cannot move the simulated hand, and a
fault found in simulation is the robot's. Pure functions of the command and a clock the
caller passes in: the bridge's is its wall clock, the simulator's its simulated time.

- A command is refused (`command_problem`) unless its velocities are finite and its
  deadline a positive integer, and (`future_problem`) where stamps share the consumer's
  clock, if it is stamped further in the future than the tolerance.
- The newest command *received* is the one in force (`CommandLatch`), never the one with
  the highest header.seq: a seq is whatever the sender wrote, and one sample claiming
  seq 2^62 would otherwise outrank every honest command for ever (issue 18, 4a).
- It is in force until the earlier of its own deadline and the arrival timeout after it
  arrived (`command_in_force`); after that the consumer holds (belts stop, fingers hold):
  a sender that stops (crashed, cut off, a one-off forgery) moves the hand for at most
  one timeout.
- Each consumer reports, in its hand states, the newest command it obeyed and when it
  first did (`first_applied`): the loop's actuation delay, which the controller can plan
  for.

Moved here from beltgrip.dynamixel.safety (which re-exports it) so that the simulator
does not depend on the motor package for it.
"""

from __future__ import annotations

import math

from beltgrip.schemas.messages import HandCommand


def command_problem(cmd: object) -> str | None:
    """Why a command must be rejected, or None if it is well-formed.

    HandCommand already refuses non-finite velocities when built or decoded; this check
    is repeated here because in-process callers (tests, the offline evaluation) can hand
    the bridge any object, and a mutated Struct is not re-validated.
    """
    if not isinstance(cmd, HandCommand):
        return f"not a HandCommand: {type(cmd).__name__}"
    for name, pair in (
        ("finger_vel_mm_s", cmd.finger_vel_mm_s),
        ("belt_vel_mm_s", cmd.belt_vel_mm_s),
    ):
        for side in ("left", "right"):
            v = getattr(pair, side)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                return f"{name}.{side} is not a finite number: {v!r}"
    if not isinstance(cmd.deadline_ns, int) or cmd.deadline_ns <= 0:
        return f"deadline_ns must be a positive integer, got {cmd.deadline_ns!r}"
    return None


def first_applied(applied: tuple[int, int], cmd: HandCommand, now_ns: int) -> tuple[int, int]:
    """(stamp, first applied ns) of the newest command obeyed, after obeying `cmd` at
    `now_ns`: a command counts from the first time it acts, by its stamp, however many
    cycles or steps it stays in force (HandState.command_stamp_ns, command_applied_ns)."""
    return applied if cmd.header.stamp_ns == applied[0] else (cmd.header.stamp_ns, now_ns)


def command_in_force(
    deadline_ns: int, received_ns: int, now_ns: int, timeout_ns: int, check_deadline: bool = True
) -> bool:
    """Whether a command received at `received_ns` still applies at `now_ns`.

    It applies until the earlier of its own deadline and `timeout_ns` after it arrived
    (the issue's "past its deadline or absent for more than 100 ms"). `check_deadline`
    False ignores the deadline, for set-ups whose stamps are not on the bridge's clock
    (a simulator's clock); the arrival timeout always applies.
    """
    if now_ns - received_ns > timeout_ns:
        return False
    return not (check_deadline and now_ns > deadline_ns)


# A command *from the future* claims to answer a frame captured after now, so its deadline
# is far ahead too and the bridge would obey it. No honest controller produces one (a
# command copies the header of the frame it answers, captured before the command was
# computed); it comes from a clock that jumped, a replayed or forged message, or a bug.
def future_problem(cmd: HandCommand, now_ns: int, tolerance_ns: int) -> str | None:
    """Why `cmd` must be refused because it is stamped in the future, or None.

    `now_ns` is the bridge's clock, on the time base of the stamps (the camera's frames are
    stamped on the robot's wall clock, which the bridge reads); `tolerance_ns` is how far
    ahead a stamp may be and still be believed. The bridge uses its command timeout
    (100 ms): far above clock-mapping noise on one machine, and a command that far ahead
    would otherwise stay in force for a whole timeout. Only meaningful where stamps and
    `now_ns` share a clock (the bridge's check_deadline)."""
    ahead = cmd.header.stamp_ns - now_ns
    if ahead > tolerance_ns:
        return (
            f"stamped {ahead / 1e6:.1f} ms in the future (more than {tolerance_ns / 1e6:.0f} ms "
            "ahead of this machine's clock): refused"
        )
    return None


class CommandLatch:
    """The command in force at one consumer: the newest accepted, by arrival.

    `submit` each command as it arrives, `in_force` when the hand is driven; both take
    the consumer's clock (`now_ns`), so this holds no clock of its own and a test drives
    it with any times. `timeout_ns` is the arrival timeout (the hand file's
    motors.command_timeout_ms) and also the future tolerance, as the bridge's; with
    `check_deadline` False (stamps not on `now_ns`'s clock) neither the deadline nor the
    future check applies, only the arrival timeout. Counting rejections is the caller's.
    """

    def __init__(self, timeout_ns: int, check_deadline: bool = True) -> None:
        if timeout_ns <= 0:
            raise ValueError(f"the arrival timeout must be > 0 ns, got {timeout_ns}")
        self.timeout_ns = timeout_ns
        self.check_deadline = check_deadline
        self.cmd: HandCommand | None = None
        self.received_ns = 0

    def submit(self, cmd: object, now_ns: int) -> str | None:
        """Take `cmd`, received at `now_ns`; returns why it was refused, or None. A refused
        command leaves the one in force as it was."""
        problem = command_problem(cmd)
        if not problem and self.check_deadline:
            problem = future_problem(cmd, now_ns, self.timeout_ns)  # type: ignore[arg-type]
        if problem:
            return problem
        assert isinstance(cmd, HandCommand)
        self.cmd, self.received_ns = cmd, now_ns
        return None

    def in_force(self, now_ns: int) -> HandCommand | None:
        """The command that applies at `now_ns`, or None: hold."""
        if self.cmd is not None and command_in_force(
            self.cmd.deadline_ns, self.received_ns, now_ns, self.timeout_ns, self.check_deadline
        ):
            return self.cmd
        return None

"""The lock-step loop: frame, observation and hand state paired by one set of rules.

Perception and controller run as two processes over the bus (nodes/perception.py,
nodes/controller.py) and, with no bus, inside `beltgrip eval` (beltgrip.eval.trial) and
`beltgrip regress` (beltgrip.recording.regress). All of them take their per-frame logic
from here, so the three cannot drift apart: the nodes call `paired_depth` and
`ControlStep`; the in-process loops call `Lockstep`, which is the two put together. No
bus, no wall clock: what arrives when is the caller's business (the nodes' waits and
watchdog, regress's reading of the recorded order).

The rules, per colour frame k:
- depth: the newest depth frame is used only if it has frame k's seq (the camera and the
  simulator publish it before the colour frame): a late depth never mixes two instants;
- camera info: the caller's (the node's newest received; regress's newest stamped at or
  before the frame; eval's the simulator's, which is the same for every frame);
- hand state: the controller plans with the newest hand state (where the motors are now),
  and eqs. (9)-(10) take the belts at the frame from the frame's own state, the first
  one stamped at or after the frame among the last `state_history` (`StateHistory`). In
  lock-step the newest state IS frame k's (state k+1 exists only after command k), so the
  two coincide there; on a live bus the newest can be frames newer. Before any hand state
  the answer is a hold with phase `no_hand_state`;
- a step that raises (a bug) is answered by a hold with phase `waiting`: it costs one
  frame, not the pipeline;
- the controller's own holds (`lost_object` when the object is not found, the goal, ...)
  come from `Controller.step`; every hold forgets the previous frame, so the next step
  does no eq. (10) cancellation across the gap;
- a dropped frame has no image, so nothing answers it: its hand state still enters the
  history (`add_state`), and the simulator applies the previous command;
- the watchdog hold (`WATCHDOG_PHASE`, when observations stop) answers no new frame: it
  carries the seq of the last observation, so a lock-step simulator never takes it for
  the next frame's answer.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from beltgrip.control.controller import Controller, ControllerParams, StateHistory
from beltgrip.hand import HandConfig
from beltgrip.perception.pipeline import Perception, PerceptionParams
from beltgrip.schemas.messages import (
    CameraInfo,
    ControllerState,
    HandCommand,
    HandState,
    Header,
    Image,
    ObjectObservation,
)

WATCHDOG_PHASE = "no_observation"  # the controller node's hold when observations stop


def paired_depth(depth: Image | None, color: Image) -> Image | None:
    """`depth` if it is the colour frame's own (same seq), else None (see module doc)."""
    return depth if depth is not None and depth.header.seq == color.header.seq else None


class ControlStep:
    """The controller's side of the loop: the hand states received and the answer to each
    observation (module doc). `on_error` hears of a step that raised (the node logs it)."""

    def __init__(
        self,
        params: ControllerParams,
        hand: HandConfig,
        state_history: int,
        on_error: Callable[[str], None] | None = None,
    ) -> None:
        self.controller = Controller(params, hand)
        self.latest: HandState | None = None
        self.history = StateHistory(state_history)
        self.on_error = on_error

    def add_state(self, state: HandState) -> None:
        self.latest = state
        self.history.add(state)

    def is_current(self, obs: ObjectObservation) -> bool:
        """Whether a hand state stamped at or after the observation has arrived: only then
        is the newest state the frame's own in lock-step (the node waits for it)."""
        return self.latest is not None and self.latest.header.stamp_ns >= obs.header.stamp_ns

    def answer(
        self, obs: ObjectObservation, state: HandState | None
    ) -> tuple[HandCommand, ControllerState]:
        """The command and state answering `obs`, planned with `state` (the node's and
        eval's: `latest`; regress's: the one the recorded order says the node had)."""
        try:
            if state is None:
                return self.controller.hold(obs.header, "no_hand_state")
            return self.controller.step(obs, state, self.history.at_frame(obs.header))
        except Exception as exc:  # a bug must cost one frame, not the loop
            if self.on_error is not None:
                self.on_error(f"step failed on seq {obs.header.seq}: {type(exc).__name__}: {exc}")
            return self.controller.hold(obs.header, "waiting")

    def hold(self, header: Header, phase: str) -> tuple[HandCommand, ControllerState]:
        return self.controller.hold(header, phase)

    def watchdog_hold(self, last: Header) -> tuple[HandCommand, ControllerState]:
        """The hold when observations stopped after `last`: its seq (already answered)
        and the newest stamp known (so that the command's deadline means something)."""
        stamp = max(last.stamp_ns, self.latest.header.stamp_ns if self.latest else 0)
        header = Header(seq=last.seq, stamp_ns=stamp, frame_id=last.frame_id)
        return self.controller.hold(header, WATCHDOG_PHASE)


class StateWait:
    """When an observation is answered on a bus: once a hand state stamped at or after it
    has arrived (`ControlStep.is_current`), when `wait_s` has passed without one, or when
    a newer observation overtakes it (nodes/controller.py says why; the dora bench's
    controller answers by this same rule). Each method returns the observations to answer
    now, in order, each with whether it goes without its own state (overtaken or waited
    out: the node's `state_wait_timeouts`). `now` is monotonic seconds: the wall clock
    decides only how long to wait, never what the answer is."""

    def __init__(self, step: ControlStep, wait_s: float) -> None:
        self.step = step
        self.wait_s = wait_s
        self.pending: ObjectObservation | None = None
        self._since = 0.0

    def state(self, state: HandState) -> list[tuple[ObjectObservation, bool]]:
        self.step.add_state(state)
        if self.pending is not None and self.step.is_current(self.pending):
            return [self._release(timed_out=False)]
        return []

    def observation(
        self, obs: ObjectObservation, now: float
    ) -> list[tuple[ObjectObservation, bool]]:
        out = [self._release(timed_out=True)] if self.pending is not None else []
        if self.step.is_current(obs) or self.step.latest is None:
            out.append((obs, False))
        else:
            self.pending, self._since = obs, now
        return out

    def due(self, now: float) -> list[tuple[ObjectObservation, bool]]:
        """The waiting observation, once `wait_s` has passed (call on every event/tick)."""
        if self.pending is not None and now - self._since >= self.wait_s:
            return [self._release(timed_out=True)]
        return []

    def left_s(self, now: float) -> float | None:
        """How long the waiting observation may still wait; None when none waits."""
        return None if self.pending is None else max(0.0, self.wait_s - (now - self._since))

    def flush(self) -> list[tuple[ObjectObservation, bool]]:
        """The waiting observation now, whatever the time (at the end of a run)."""
        return [self._release(timed_out=True)] if self.pending is not None else []

    def _release(self, timed_out: bool) -> tuple[ObjectObservation, bool]:
        obs, self.pending = self.pending, None
        assert obs is not None
        return obs, timed_out


class Answer(NamedTuple):
    """One colour frame's way through the loop."""

    obs: ObjectObservation
    cmd: HandCommand
    state: ControllerState


class Lockstep:
    """Perception and controller in one process, no bus: `add_state` for every frame's
    hand state, then `frame` for its image (or `perceive` and `control.answer` apart,
    where the caller decides which state answers, as regress does)."""

    def __init__(
        self,
        perception: PerceptionParams,
        controller: ControllerParams,
        hand: HandConfig,
        state_history: int,
    ) -> None:
        if perception.direction != controller.direction:  # see pipeline._check_one_direction
            raise ValueError(
                f"perception direction {perception.direction!r} and controller direction "
                f"{controller.direction!r} differ: the contacts would be the other side's"
            )
        self.perception = Perception(perception, hand)
        self.control = ControlStep(controller, hand, state_history)

    def add_state(self, state: HandState) -> None:
        self.control.add_state(state)

    def perceive(
        self, color: Image, info: CameraInfo | None, depth: Image | None
    ) -> ObjectObservation:
        return self.perception.step(color, info, paired_depth(depth, color))

    def frame(self, color: Image, info: CameraInfo | None, depth: Image | None) -> Answer:
        """The frame's observation, answered with the newest hand state."""
        obs = self.perceive(color, info, depth)
        cmd, cs = self.control.answer(obs, self.control.latest)
        return Answer(obs, cmd, cs)

"""The controller node: perception.object + hand.state -> control.command + control.state.

A thin shell around `beltgrip.lockstep.ControlStep` (the pairing rules, shared with
`beltgrip eval` and `beltgrip regress`; the logic is `beltgrip.control.controller`). What
is the node's own is when to answer, which only a bus makes a question:

- Waiting: an observation is answered once a hand state stamped at or after it has arrived
  (`ControlStep.is_current`), waiting at most `state_wait_s`, or when a newer observation
  overtakes it. The two arrive by different routes (simulator/motor bridge -> router and
  camera -> perception -> router) and Zenoh orders messages per publisher only, so
  without the wait a lock-step run could pair frame k with state k-1 on one run and state
  k on the next. In lock-step the state of frame k is then always the one used (state k+1
  cannot exist before command k); on the robot the motor state (100 Hz, read after the
  exposure) is normally already newer than the frame, so nothing waits.
- Every observation gets exactly one command and one ControllerState, with the
  observation's header; a step that fails is logged and answered by a hold.
- Watchdog: when no observation has arrived for `observation_timeout_s` (checked on
  ticks) since the last one, the node publishes `ControlStep.watchdog_hold`s, once per
  tick until observations return. Before the first observation there is nothing to hold:
  the motor bridge's own watchdog keeps the hand still. The wall clock is used ONLY for
  this watchdog and the wait; the controller's time step comes from the stamps.
- Goals arrive on control.goal. One outside the hand's workspace (non-finite, X beyond
  the fingers' opening, Y off the belts, |theta| over 10 revolutions:
  beltgrip.control.workspace) is refused and the current goal kept: counted
  `goals_rejected`, and the reason logged for the first of each run of refusals only (a
  flood of forged goals must not flood the log). A message the runtime could not decode
  never reaches this loop.
"""

from __future__ import annotations

import time

from beltgrip.bus.runtime import NodeContext
from beltgrip.calibration import store
from beltgrip.control.controller import ControllerParams
from beltgrip.hand import ConfigError
from beltgrip.lockstep import ControlStep, StateWait
from beltgrip.schemas.messages import (
    ControllerState,
    Goal,
    HandCommand,
    HandState,
    Header,
    ObjectObservation,
)

STOP_RANK = 1  # after the sources (camera, sim), before consumers (recorder, router)


class Params(ControllerParams, forbid_unknown_fields=True):
    """Every ControllerParams field, plus the node's tick period."""

    tick_s: float = 0.05
    state_wait_s: float = 0.05  # longest wait for a hand state as new as the observation
    # hand states kept to find each frame's own (0.64 s of the motor bridge's 100 Hz)
    state_history: int = 64


def run(ctx: NodeContext, params: Params) -> int:
    if ctx.hand is None:
        ctx.error("the controller needs the hand configuration (pipeline `hand`)")
        return 2
    try:
        _, line = store.for_node(ctx.calibration_path)
    except ConfigError as exc:
        ctx.error(str(exc))
        return 2
    # The controller's own model is the hand file's; the calibration reaches it through
    # the finger positions the motor bridge reports and the camera pose capture publishes.
    ctx.log(f"{line}; finger X and camera pose arrive calibrated from the bridge and capture")
    try:
        step = ControlStep(params, ctx.hand, params.state_history, on_error=ctx.error)
    except ValueError as exc:  # a goal the hand cannot pursue (the loader checks it first)
        ctx.error(str(exc))
        return 2
    pub_cmd = ctx.publisher("control.command")
    pub_state = ctx.publisher("control.state")
    ctx.subscribe("hand.state")
    ctx.subscribe("control.goal")
    ctx.subscribe("perception.object")

    last_header: Header | None = None
    last_obs_wall = time.monotonic()
    last_hold_wall = 0.0
    timed_out = False

    wait = StateWait(step, params.state_wait_s)
    refusing = False  # the last goal was refused (its reason logged)

    def publish(out: tuple[HandCommand, ControllerState]) -> None:
        cmd, cs = out
        pub_cmd.put(cmd)
        pub_state.put(cs)
        ctx.count(f"phase:{cmd.phase}")

    def answer(due: list[tuple[ObjectObservation, bool]]) -> None:
        for obs, waited_out in due:
            if waited_out:
                ctx.count("state_wait_timeouts")
            publish(step.answer(obs, step.latest))

    for ev in ctx.events(timeout_s=min(params.tick_s, params.state_wait_s)):
        msg = ev.msg
        now = time.monotonic()
        if isinstance(msg, HandState):
            answer(wait.state(msg))
        elif isinstance(msg, Goal):
            try:
                step.controller.set_goal(msg)
            except ValueError as exc:
                ctx.count("goals_rejected")
                if not refusing:  # later ones, until a goal is accepted, only counted
                    ctx.log(f"goal seq {msg.header.seq} refused, the current one kept: {exc}")
                refusing = True
            else:
                ctx.count("goals")
                refusing = False
        elif isinstance(msg, ObjectObservation):
            last_obs_wall = now
            last_header = msg.header
            if timed_out:
                ctx.log("observations resumed")
                timed_out = False
            answer(wait.observation(msg, now))  # an older one waiting is answered first
        answer(wait.due(now))
        if (
            last_header is not None
            and now - last_obs_wall > params.observation_timeout_s
            and now - last_hold_wall >= params.tick_s
        ):
            last_hold_wall = now
            if not timed_out:
                ctx.log(f"no observation for {params.observation_timeout_s} s: holding")
                timed_out = True
            publish(step.watchdog_hold(last_header))
    return 0

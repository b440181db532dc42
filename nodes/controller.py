"""The controller node: perception.object + hand.state -> control.command + control.state.

A thin shell around `beltgrip.control.controller.Controller` (all logic lives there).

- Pairing: each observation is planned with the LATEST hand state received, but not
  before a hand state stamped at or after the observation has arrived (waiting at most
  `state_wait_s`). The two arrive by different routes (simulator/motor bridge -> router
  and camera -> perception -> router) and Zenoh orders messages per publisher only, so
  without the wait a lock-step run could pair frame k with state k-1 on one run and state
  k on the next. In lock-step the state of frame k is then always the one used (state k+1
  cannot exist before command k); on the robot the motor state (100 Hz, read after the
  exposure) is normally already newer than the frame, so nothing waits.
- Eqs. (9)-(10) also get the FIRST state at or after the frame's stamp among the last
  `state_history` (`Controller.step`'s `frame_state`): the belts' displacement must span
  the frames' own interval, and on a live bus the latest state can be frames newer.
- Every observation gets exactly one command and one ControllerState, with the
  observation's header. Before any hand state has arrived the answer is a hold with phase
  `no_hand_state`.
- Watchdog: when no observation has arrived for `observation_timeout_s` (checked on
  ticks) since the last one, the node publishes hold commands with phase
  `no_observation`, once per tick until observations return. A hold answers no new
  frame: it carries the seq of the last observation (already answered, so a lock-step
  simulator waiting for the next frame never takes it for an answer) and the newest
  stamp known (so its deadline means something). Before the first observation there is
  nothing to hold: the motor bridge's own watchdog keeps the hand still. The wall clock
  is used ONLY for this watchdog; the controller's time step comes from the stamps.
- Goals arrive on control.goal; a goal that cannot be used is reported (ctx.error) and
  ignored. A message the runtime could not decode never reaches this loop.
"""

from __future__ import annotations

import time

from beltgrip.control.controller import Controller, ControllerParams, StateHistory
from beltgrip.nodes.runtime import NodeContext
from beltgrip.schemas.messages import Goal, HandState, Header, ObjectObservation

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
    controller = Controller(params, ctx.hand)
    pub_cmd = ctx.publisher("control.command")
    pub_state = ctx.publisher("control.state")
    ctx.subscribe("hand.state")
    ctx.subscribe("control.goal")
    ctx.subscribe("perception.object")

    latest_state: HandState | None = None
    recent_states = StateHistory(params.state_history)
    last_header: Header | None = None
    last_obs_wall = time.monotonic()
    last_hold_wall = 0.0
    timed_out = False

    pending: ObjectObservation | None = None
    pending_since = 0.0

    def publish(cmd_state: tuple) -> None:
        cmd, cs = cmd_state
        pub_cmd.put(cmd)
        pub_state.put(cs)

    def answer(obs: ObjectObservation) -> None:
        try:
            if latest_state is None:
                out = controller.hold(obs.header, "no_hand_state")
            else:
                out = controller.step(obs, latest_state, recent_states.at_frame(obs.header))
        except Exception as exc:  # a bug must cost one frame, not the node
            ctx.error(f"step failed on seq {obs.header.seq}: {type(exc).__name__}: {exc}")
            out = controller.hold(obs.header, "waiting")
        publish(out)
        ctx.count(f"phase:{out[0].phase}")

    def state_is_current(obs: ObjectObservation) -> bool:
        return latest_state is not None and latest_state.header.stamp_ns >= obs.header.stamp_ns

    for ev in ctx.events(timeout_s=min(params.tick_s, params.state_wait_s)):
        msg = ev.msg
        if isinstance(msg, HandState):
            latest_state = msg
            recent_states.add(msg)
            if pending is not None and state_is_current(pending):
                answer(pending)
                pending = None
        elif isinstance(msg, Goal):
            try:
                controller.set_goal(msg)
                ctx.count("goals")
            except ValueError as exc:
                ctx.error(f"goal ignored: {exc}")
        elif isinstance(msg, ObjectObservation):
            last_obs_wall = time.monotonic()
            last_header = msg.header
            if timed_out:
                ctx.log("observations resumed")
                timed_out = False
            if pending is not None:  # a newer frame: the older one is answered as it stands
                ctx.count("state_wait_timeouts")
                answer(pending)
                pending = None
            if state_is_current(msg) or latest_state is None:
                answer(msg)
            else:
                pending, pending_since = msg, time.monotonic()
        now = time.monotonic()
        if pending is not None and now - pending_since >= params.state_wait_s:
            ctx.count("state_wait_timeouts")
            answer(pending)
            pending = None
        if (
            last_header is not None
            and now - last_obs_wall > params.observation_timeout_s
            and now - last_hold_wall >= params.tick_s
        ):
            last_hold_wall = now
            if not timed_out:
                ctx.log(f"no observation for {params.observation_timeout_s} s: holding")
                timed_out = True
            stamp = max(last_header.stamp_ns, latest_state.header.stamp_ns if latest_state else 0)
            header = Header(seq=last_header.seq, stamp_ns=stamp, frame_id=last_header.frame_id)
            publish(controller.hold(header, "no_observation"))
            ctx.count("phase:no_observation")
    return 0

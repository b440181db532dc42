"""The controller node: perception.object + hand.state -> control.command + control.state.

A thin shell around `beltgrip.control.controller.Controller` (all logic lives there).

- Pairing: each observation is planned with the LATEST hand state received. In lock-step
  with the simulator the hand state of frame k is published before the observation of
  frame k (perception takes longer than a motor read), so the latest state is that frame's;
  on the robot it is the most recent motor read, at most one motor cycle old.
- Every observation gets exactly one command and one ControllerState, with the
  observation's header. Before any hand state has arrived the answer is a hold with phase
  `no_hand_state`.
- Watchdog: when no observation has arrived for `observation_timeout_s` (checked on
  ticks) the node publishes hold commands with phase `no_observation`, once per tick
  until observations return. The wall clock is used ONLY for this watchdog; the
  controller's time step comes from the message stamps.
- Goals arrive on control.goal; a goal that cannot be used is reported (ctx.error) and
  ignored. A message the runtime could not decode never reaches this loop.
"""

from __future__ import annotations

import time

from beltgrip.control.controller import Controller, ControllerParams
from beltgrip.nodes.runtime import NodeContext
from beltgrip.schemas.messages import Goal, HandState, Header, ObjectObservation

STOP_RANK = 1  # after the sources (camera, sim), before consumers (recorder, router)


class Params(ControllerParams, forbid_unknown_fields=True):
    """Every ControllerParams field, plus the node's tick period."""

    tick_s: float = 0.05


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
    last_header: Header | None = None
    last_obs_wall = time.monotonic()
    last_hold_wall = 0.0
    timed_out = False

    def publish(cmd_state: tuple) -> None:
        cmd, cs = cmd_state
        pub_cmd.put(cmd)
        pub_state.put(cs)

    for ev in ctx.events(timeout_s=params.tick_s):
        msg = ev.msg
        if isinstance(msg, HandState):
            latest_state = msg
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
            try:
                if latest_state is None:
                    out = controller.hold(msg.header, "no_hand_state")
                else:
                    out = controller.step(msg, latest_state)
            except Exception as exc:  # a bug must cost one frame, not the node
                ctx.error(f"step failed on seq {msg.header.seq}: {type(exc).__name__}: {exc}")
                out = controller.hold(msg.header, "waiting")
            publish(out)
            ctx.count(f"phase:{out[0].phase}")
        now = time.monotonic()
        if now - last_obs_wall > params.observation_timeout_s and (
            now - last_hold_wall >= params.tick_s
        ):
            last_hold_wall = now
            if not timed_out:
                ctx.log(f"no observation for {params.observation_timeout_s} s: holding")
                timed_out = True
            # The hold answers no frame: it carries the newest stamp known (the hand
            # state's, else the last observation's) so its deadline is meaningful.
            header = latest_state.header if latest_state is not None else last_header
            publish(controller.hold(header or Header(seq=0, stamp_ns=0), "no_observation"))
            ctx.count("phase:no_observation")
    return 0

"""The perception node: camera.color (+ camera.info, camera.depth) -> perception.object and
perception.overlay.

A thin shell around `beltgrip.perception.pipeline.Perception` (all logic lives there):

- every colour frame gets exactly one ObjectObservation with the frame's header; before
  any CameraInfo it is found=False with the reason ("no camera info received yet");
- depth is used when a depth frame with the colour frame's seq has arrived
  (`beltgrip.lockstep.paired_depth`, the rule eval and regress share);
- the overlay (the paper's Fig. 8) is drawn on every `overlay_every`-th frame with the
  latest ControllerState, if any (0 = no overlay);
- a frame the pipeline cannot use is answered found=False, never an exception; a failure
  while drawing the overlay costs the overlay, not the observation;
- `colour_of = "NAME"`: the colour mode with the HSV ranges `beltgrip calibrate colour`
  stored for that object in the pipeline's calibration file (a missing file or object is
  an error naming it at start, never a silent fall-back to other ranges).
"""

from __future__ import annotations

from pathlib import Path

import msgspec

from beltgrip.bus.runtime import NodeContext
from beltgrip.calibration import store
from beltgrip.hand import ConfigError
from beltgrip.lockstep import paired_depth
from beltgrip.perception.overlay import Fig8
from beltgrip.perception.pipeline import Perception, PerceptionParams
from beltgrip.schemas.messages import CameraInfo, ControllerState, Image

STOP_RANK = 1  # with the controller: after the sources, before recorder and router


class Params(PerceptionParams, forbid_unknown_fields=True):
    """Every PerceptionParams field, plus how often the overlay is drawn."""

    overlay_every: int = 1
    latest_frame_only: bool = True  # skip (and count) frames a newer one has overtaken
    colour_of: str = ""  # an object of the calibration's [colours]: its ranges, colour mode


def calibrated_colours(params: Params, calibration_path: Path | None) -> Params:
    """`params` with the calibration's ranges for `colour_of` (ConfigError naming what is
    missing); unchanged when `colour_of` is empty."""
    if not params.colour_of:
        return params
    cal, line = store.for_node(calibration_path)
    if cal is None:
        raise ConfigError(f"colour_of = {params.colour_of!r}, but {line}")
    entry = cal.colours.get(params.colour_of)
    if entry is None:
        known = ", ".join(cal.colours) or "none"
        raise ConfigError(
            f"{calibration_path}: no colours for {params.colour_of!r} (it has: {known});"
            f" make them: beltgrip calibrate colour --object {params.colour_of}"
        )
    return msgspec.structs.replace(params, mode="color", object_hsv=list(entry.object_hsv))


def run(ctx: NodeContext, params: Params) -> int:
    try:
        params = calibrated_colours(params, ctx.calibration_path)
    except ConfigError as exc:
        ctx.error(str(exc))
        return 2
    if params.colour_of:
        ctx.log(f"colour mode with the calibrated ranges of {params.colour_of!r}")
    perception = Perception(params, ctx.hand)
    fig8 = Fig8(params.direction)  # the overlay: theta counted from this run's first frame
    pub_obs = ctx.publisher("perception.object")
    pub_overlay = ctx.publisher("perception.overlay") if params.overlay_every > 0 else None
    ctx.subscribe("camera.info")
    ctx.subscribe("camera.depth")
    ctx.subscribe("control.state")
    # The newest frame only: a frame that waited behind a slower one is stale for control
    # (on the robot, latency matters more than completeness; the recorder keeps them all).
    # In lock-step only one frame is ever in flight, so nothing is skipped there.
    ctx.subscribe("camera.color", keep="latest" if params.latest_frame_only else None)
    info: CameraInfo | None = None
    depth: Image | None = None
    ctrl: ControllerState | None = None
    n = 0
    for ev in ctx.events(timeout_s=0.1):
        msg = ev.msg
        if ev.topic == "camera.info" and isinstance(msg, CameraInfo):
            info = msg
        elif ev.topic == "camera.depth" and isinstance(msg, Image):
            depth = msg
        elif ev.topic == "control.state" and isinstance(msg, ControllerState):
            ctrl = msg
        elif ev.topic == "camera.color" and isinstance(msg, Image):
            obs = perception.step(msg, info, paired_depth(depth, msg))
            pub_obs.put(obs)
            ctx.count("found" if obs.found else "not_found")
            if not obs.found:
                ctx.count(f"not_found:{obs.reason.split(':')[0][:40]}")
            n += 1
            if pub_overlay is not None and n % params.overlay_every == 0:
                try:
                    pub_overlay.put(fig8.image(msg, obs, ctrl, perception.last_projection))
                except Exception as exc:  # drawing must not cost the observation
                    ctx.error(f"overlay not drawn: {type(exc).__name__}: {exc}")
    return 0

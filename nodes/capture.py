"""Capture node: a RealSense D405 (or a recording of one) onto camera.color/depth/info.

Publishes, per exposure, colour (bgr8), depth aligned to colour (z16, when `depth`) and
the colour stream's CameraInfo, all three with one header: seq from the device frame
counter, stamp_ns the exposure on the bus clock (beltgrip.capture.timing). Counters in
NodeStatus: frames, frame_gaps, frames_missing, dropped_queue_full, color_without_depth,
depth_unmatched, clock_resets, stamps_clamped, seq_restarts, disconnects, reconnects.

The camera's pose in CameraInfo: the `[camera]` section of the pipeline's calibration
file (`beltgrip calibrate camera`) when there is one, else the hand file's nominal pose;
the node says which at start, and warns when the calibration was made with a camera of
another serial number (then re-run the calibration: the pose is that camera's).

No camera, or a mode it does not offer, at start: a clear error and exit code 2 (also a
calibration file that cannot be read or holds no rigid transform). A camera that
disappears while streaming: reported (last_error) and reopened every `retry_s` until it
is back or the node is stopped. A recording (`bag`): played through the same code;
the node exits 0 at its end.
"""

from __future__ import annotations

from collections.abc import Callable

from beltgrip.bus.runtime import NodeContext
from beltgrip.calibration import store
from beltgrip.calibration.camera import TargetError, checked_transform, pose_summary
from beltgrip.camera_model import T_hand_camera, face_distance_mm
from beltgrip.capture.realsense import (
    CameraDisconnected,
    CaptureError,
    RealSenseCapture,
    StreamState,
    open_capture,
)
from beltgrip.capture.settings import CaptureSettings
from beltgrip.capture.timing import ClockMapper
from beltgrip.hand import ConfigError, HandConfig, load_hand

STOP_RANK = 0  # a source: stops first


class Params(CaptureSettings, forbid_unknown_fields=True):
    """See beltgrip.capture.settings.CaptureSettings (same fields)."""


def run(ctx: NodeContext, params: Params) -> int:
    hand = ctx.hand or load_hand()
    # a bag played with real_time = false goes as fast as the consumers take it: it
    # waits rather than drop (runtime.publisher_qos); a camera never waits
    paced = bool(params.bag) and not params.real_time
    pubs = {
        name: ctx.publisher(f"camera.{name}", paced_by_consumers=paced)
        for name in ("color", "depth", "info")
    }
    state = StreamState(clock=ClockMapper(params.clock_window_s))
    try:
        camera_cal = _camera_calibration(ctx, hand)
    except (ConfigError, TargetError) as exc:
        ctx.error(str(exc))
        return 2
    T_cal = camera_cal.T_hand_camera if camera_cal is not None else None

    def opened() -> RealSenseCapture:
        cap = open_capture(
            params, hand, base_dir=ctx.pipeline_dir, state=state, count=ctx.count, log=ctx.log,
            T_calibrated=T_cal,
        )  # fmt: skip
        if camera_cal is not None and camera_cal.serial and camera_cal.serial != cap.serial:
            ctx.log(
                f"warning: the camera calibration was made with camera {camera_cal.serial!r}, "
                f"this is {cap.serial or 'a camera without a serial'!r}: its pose is the other "
                "camera's until `beltgrip calibrate camera` is run with this one"
            )
        return cap

    if params.start_delay_s and ctx.stopping.wait(params.start_delay_s):
        return 0
    try:
        cap = opened()
    except CaptureError as exc:
        ctx.error(str(exc))
        return 2
    try:
        while not ctx.stopping.is_set():
            try:
                frame = cap.read(timeout_s=0.1)
            except CameraDisconnected as exc:
                ctx.count("disconnects")
                ctx.error(f"{exc}; retrying every {params.retry_s:g} s")
                cap.stop()
                cap = _reopen(ctx, params, state, opened)
                if cap is None:
                    return 0
                continue
            if frame is None:
                if cap.finished:
                    ctx.log(f"end of recording: {cap.counters.get('frames', 0)} frames")
                    return 0
                continue
            # colour last: a consumer that waits for colour finds depth and info there
            pubs["info"].put(frame.info)
            if frame.depth is not None:
                pubs["depth"].put(frame.depth)
            pubs["color"].put(frame.color)
    finally:
        if cap is not None:
            cap.stop()
    return 0


def _camera_calibration(ctx: NodeContext, hand: HandConfig) -> store.CameraCalibration | None:
    """The pipeline's camera calibration (None: the nominal pose), logged either way."""
    cal, line = store.for_node(ctx.calibration_path)
    ctx.log(line)
    cam = cal.camera if cal is not None else None
    if cam is None:
        ctx.log("camera pose: nominal (hand file)")
        return None
    where = f"{ctx.calibration_path}: camera.T_hand_camera"
    try:
        T = checked_transform(cam.T_hand_camera)
        face_distance_mm(hand, cam.T_hand_camera)  # the camera sees the face plane
    except (TargetError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    ctx.log(
        f"camera pose: calibrated {cam.made} with camera {cam.serial or '(serial unknown)'}, "
        f"{cam.reprojection_px:.2f} px over {cam.views} views: "
        f"{pose_summary(T, T_hand_camera(hand))}"
    )
    return cam


def _reopen(
    ctx: NodeContext,
    params: Params,
    state: StreamState,
    opened: Callable[[], RealSenseCapture],
) -> RealSenseCapture | None:
    """Reopen the camera until it is back (None if the node is stopped first)."""
    state.restart()
    while not ctx.stopping.wait(params.retry_s):
        try:
            cap = opened()
        except CaptureError as exc:
            ctx.count("reopen_failures")
            ctx.last_error = f"camera not back yet: {exc}"
            continue
        ctx.count("reconnects")
        ctx.log("camera reconnected")
        ctx.last_error = ""
        return cap
    return None

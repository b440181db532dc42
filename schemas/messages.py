"""Every message on the bus, one msgspec Struct each.

The wire format is plain MessagePack maps keyed by field name, so any msgpack reader
(the `msgpack` package, a C++ or Rust node) can read them without this project. Each type
carries a version; its stable name `beltgrip.<Type>.v<N>` is the MCAP schema name.
Change a field's meaning or remove one: bump the version.

Units are in the field names (`_mm`, `_mm_s`, `_rad`, `_ns`, `_ma`). Points are
`(x, y)` pairs: hand millimetres (X right, Y up, origin between the finger bases at belt
mid-height, see pipelines/hand.toml) or image pixels `(u, v)` (v grows downward).

`__post_init__` runs on decode as well as on construction, so a message that violates
an invariant (image size, non-finite command) can neither be decoded nor built.
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import msgspec

Point = tuple[float, float]


class Message(msgspec.Struct, forbid_unknown_fields=True):
    """Base of all bus messages: gives each type its versioned schema name."""

    VERSION: ClassVar[int] = 1

    @classmethod
    def schema_name(cls) -> str:
        return f"beltgrip.{cls.__name__}.v{cls.VERSION}"


class Header(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """Source stamp and sequence of the data, set once where the data is born.

    `stamp_ns` is the time of capture (camera exposure, motor read, simulator time), not of
    processing: every downstream message that derives from a frame copies its header, so
    the controller's time step and any latency figure come from stamps alone.
    """

    seq: int
    stamp_ns: int
    frame_id: str = ""

    def __post_init__(self) -> None:
        if self.seq < 0:
            raise ValueError(f"seq must be >= 0, got {self.seq}")


class LR(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A left/right pair (fingers or belts)."""

    left: float
    right: float

    def finite(self) -> bool:
        return math.isfinite(self.left) and math.isfinite(self.right)


_BYTES_PER_PIXEL = {"bgr8": 3, "mono8": 1, "z16": 2}


class Image(Message):
    """A raw camera image; `z16` depth is little-endian uint16 times CameraInfo.depth_scale_m.

    `data` is decoded as a read-only view into the received buffer rather than copied
    out of it: a 1.2 MB frame's copy, and its fresh pages, cost perception 0.1 ms p50
    and over 1 ms at p99 on every frame (docs/benchmarks.md). It is a plain bytes-like
    field on the wire (MessagePack bin, JSON Schema base64), and whoever builds an Image
    passes any bytes-like object (a camera's `bytes`). A view cannot be pickled: copy it
    with `bytes(img.data)` first."""

    header: Header
    width: int
    height: int
    encoding: Literal["bgr8", "mono8", "z16"]
    step: int
    data: memoryview

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        row = self.width * _BYTES_PER_PIXEL[self.encoding]
        if self.step < row:
            raise ValueError(f"step {self.step} < width*bytes_per_pixel {row}")
        if len(self.data) != self.step * self.height:
            raise ValueError(
                f"data has {len(self.data)} bytes, step*height is {self.step * self.height}"
            )


class CameraInfo(Message):
    """Pinhole intrinsics and the pose of the camera in the hand frame.

    `T_hand_camera` is the 4x4 row-major transform taking camera-frame points (x right,
    y down, z forward, mm) to hand-frame points (mm). `plane_distance_mm` is the depth of the
    object's visible face along the optical axis, used when no depth image is at hand.
    """

    header: Header
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: list[float]
    depth_scale_m: float
    T_hand_camera: list[float]
    plane_distance_mm: float

    def __post_init__(self) -> None:
        if len(self.T_hand_camera) != 16:
            raise ValueError(f"T_hand_camera needs 16 values, got {len(self.T_hand_camera)}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx} fy={self.fy}")


MotorHealthState = Literal["ok", "stale", "fault"]


class MotorHealth(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """One motor as the bridge last knew it.

    `stale`: its last read failed, but for less than the fault time (a lost reply is
    retried next cycle). `fault`: it failed for longer, or reported a hardware error, a
    watchdog expiry, torque off or a reboot; `reason` names it. `age_ms` is the time since
    its last good read (0 when read this cycle). `torque_on` is Torque Enable as last read.
    `needs_reboot`: a shutdown error, which only a Reboot instruction clears."""

    state: MotorHealthState
    reason: str = ""
    age_ms: float = 0.0
    torque_on: bool = True
    needs_reboot: bool = False


class HandState(Message):
    """What the motors (or the simulator's model of them) report each cycle.

    Finger position is the belt surface's X in the hand frame (left negative, right
    positive); belt position is the surface's travel along +Y. Motor order in the lists:
    finger_left, finger_right, belt_left, belt_right.
    """

    header: Header
    finger_pos_mm: LR
    finger_vel_mm_s: LR
    belt_pos_mm: LR
    belt_vel_mm_s: LR
    current_ma: list[float]
    hw_error: list[int]
    # True only when every motor's Torque Enable was read as 1 (never assumed).
    torque_enabled: bool
    # Per motor: read successfully this cycle (empty: all, e.g. from the simulator).
    motor_ok: list[bool] = []
    # Per motor, in the order above: the bridge's verdict (empty: all ok, the simulator).
    health: list[MotorHealth] = []
    # The newest command the motors were given: its stamp (its frame's exposure) and when
    # they were first given it, on this state's clock; 0 and 0 before the first. Their
    # difference is the loop's actuation delay, which the controller can plan for
    # (ControllerParams.actuation_delay_s = "measured").
    command_stamp_ns: int = 0
    command_applied_ns: int = 0

    def command_delay_ns(self) -> int | None:
        """The newest command's delay, exposure to the motors first given it; None before
        the first command."""
        if self.command_stamp_ns <= 0:
            return None
        return self.command_applied_ns - self.command_stamp_ns

    def healthy(self) -> bool:
        """Every motor ok: the only state a controller may plan a motion on."""
        return all(h.state == "ok" for h in self.health)


class ObjectObservation(Message):
    """Perception's answer for one colour frame (paper V-B, Fig. 8).

    The header is the image's header. Fields in mm are what the controller uses; the
    pixel fields are kept for the overlay. Angles in radians; `theta_rad` is cumulative
    (unwrapped), so one revolution reads 2*pi. When `found` is false, `reason` says why
    and the geometric fields are empty or zero and must not be used.
    """

    header: Header
    found: bool
    reason: str = ""
    marker_found: bool = False
    contour_px: list[Point] = []
    contour_mm: list[Point] = []
    hull_px: list[Point] = []
    hull_mm: list[Point] = []
    centroid_px: Point = (0.0, 0.0)
    centroid_mm: Point = (0.0, 0.0)
    contact_left_px: Point = (0.0, 0.0)
    contact_right_px: Point = (0.0, 0.0)
    contact_left_mm: Point = (0.0, 0.0)
    contact_right_mm: Point = (0.0, 0.0)
    next_left_px: Point = (0.0, 0.0)
    next_right_px: Point = (0.0, 0.0)
    next_left_mm: Point = (0.0, 0.0)
    next_right_mm: Point = (0.0, 0.0)
    rot_center_px: Point = (0.0, 0.0)
    rot_center_mm: Point = (0.0, 0.0)
    marker_px: Point = (0.0, 0.0)
    beta_left_rad: float = 0.0
    beta_right_rad: float = 0.0
    theta_rad: float = 0.0
    processing_ms: float = 0.0


class HandCommand(Message):
    """Velocity commands for the four motors, answering one frame.

    The header is the header of the frame answered (its seq and source stamp), so the
    simulator's lock-step clock and latency measurements can pair commands with frames.
    `deadline_ns` (same time base as stamps) is when the command stops being valid: after
    it the motor bridge stops the belts and holds the fingers. Non-finite values cannot be
    built or decoded.
    """

    header: Header
    finger_vel_mm_s: LR
    belt_vel_mm_s: LR
    deadline_ns: int
    method: str = ""
    phase: str = ""
    # The seq of the hand state the step was planned with (-1: a hold, which plans nothing).
    # On a bus the controller's newest state is whatever arrived first, and the recorder
    # cannot tell which that was from its own receive order (each publisher reaches it by
    # its own link); `beltgrip regress` replays the step with this state.
    state_seq: int = -1

    def __post_init__(self) -> None:
        if not (self.finger_vel_mm_s.finite() and self.belt_vel_mm_s.finite()):
            raise ValueError("command velocities must be finite")


Phase = Literal[
    "rotating", "goal_reached", "lost_object", "no_observation", "no_hand_state", "waiting"
]


class ControllerState(Message):
    """Every intermediate quantity of the paper's eqs. (1)-(11) for one frame (diagnostics)."""

    header: Header
    method: str
    phase: str
    dt_s: float = 0.0
    R_mm: float = 0.0
    beta_left_rad: float = 0.0
    beta_right_rad: float = 0.0
    contact_left_mm: Point = (0.0, 0.0)
    contact_right_mm: Point = (0.0, 0.0)
    rot_center_mm: Point = (0.0, 0.0)
    psi_rad: float = 0.0
    dtheta_f_max_rad: float = 0.0
    dtheta_b_max_rad: float = 0.0
    dtheta_max_rad: float = 0.0
    dtheta_goal_rad: float = 0.0
    dtheta_hat_rad: float = 0.0
    # The delay planned for, frame to command acting (controller param actuation_delay_s,
    # fixed or measured; 0 without one), and the rotation the belts give the object over
    # it: eq. (3)'s prediction turns the contour by this plus dtheta_hat.
    actuation_delay_s: float = 0.0
    dtheta_delay_rad: float = 0.0
    phi_rad: float = 0.0
    delta_deflect_mm: float = 0.0
    dtheta_obs_rad: float = 0.0
    dtheta_b_rad: float = 0.0
    dtheta_hat_b_left_rad: float = 0.0
    dtheta_hat_b_right_rad: float = 0.0
    predicted_contour_mm: list[Point] = []
    predicted_contact_left_mm: Point = (0.0, 0.0)
    predicted_contact_right_mm: Point = (0.0, 0.0)
    predicted_centroid_mm: Point = (0.0, 0.0)
    finger_disp_mm: LR = LR(0.0, 0.0)
    belt_disp_mm: LR = LR(0.0, 0.0)


class Goal(Message):
    """Where the object should go. `continuous` fixes delta theta goal large (paper VII-A)."""

    header: Header
    x_mm: float
    y_mm: float
    theta_rad: float
    continuous: bool = False


class MotorRequest(Message):
    """An operator's request to the motor bridge (`beltgrip reboot-motors`).

    `reboot`: send a Reboot instruction to `motor` (a role, e.g. "belt_left", or "" for
    every motor whose health says needs_reboot), then re-configure it; the only way out of
    a Shutdown error, which the bridge never clears on its own (health.py says why)."""

    header: Header
    action: Literal["reboot"]
    motor: str = ""


TrialStatus = Literal["running", "success", "drop", "stall", "timeout"]


class SimTruth(Message):
    """The simulator's ground truth for one frame; `theta_rad` is cumulative."""

    header: Header
    x_mm: float
    y_mm: float
    theta_rad: float
    status: TrialStatus
    contact_left: bool
    contact_right: bool
    sim_time_s: float
    object_name: str = ""
    detail: str = ""


class NodeStatus(Message):
    """A node's heartbeat: state, counters (received, published, rejected, ...), last error."""

    header: Header
    node: str
    state: Literal["starting", "running", "stopping", "error"]
    counters: dict[str, int] = {}
    rates_hz: dict[str, float] = {}
    gauges: dict[str, float] = {}  # latest values: cycle times in ms, queue depths, ...
    last_error: str = ""


ALL_MESSAGES: tuple[type[Message], ...] = (
    Image,
    CameraInfo,
    HandState,
    ObjectObservation,
    HandCommand,
    ControllerState,
    Goal,
    MotorRequest,
    SimTruth,
    NodeStatus,
)

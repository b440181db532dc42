"""The signals a person plots while the hand runs: one flat JSON message per bus message.

Rotation (perceived, and true in simulation), finger positions and width, belt
velocities measured and commanded, and the controller's phase with the quantities of its
equations. Flat Structs with units in the field names, so that a Foxglove Plot panel
takes `hand0/view/hand.width_mm` as it is, and a State Transitions panel the phase.

`turned_deg` is the rotation since the run's first measurement, the way the demo's live
line, its plot and the overlay's caption count it (beltgrip/perception/overlay.py,
Fig8): the raw angles (`theta_deg`) of the camera and of the simulator differ by the
marker's placement, the turned ones do not.
"""

from __future__ import annotations

import math
import typing

import msgspec

from beltgrip.schemas.messages import (
    ControllerState,
    HandCommand,
    HandState,
    ObjectObservation,
    Phase,
    SimTruth,
)

PHASES: tuple[str, ...] = typing.get_args(Phase)


class Time(msgspec.Struct):
    sec: int
    nsec: int


def _time(ns: int) -> Time:
    ns = max(0, int(ns))
    return Time(ns // 1_000_000_000, ns % 1_000_000_000)


def _deg(rad: float) -> float:
    return math.degrees(rad)


class PerceptionSignal(msgspec.Struct):
    """What perception measured in one frame (perception.object): the object's rotation
    (raw, and turned since the first frame its marker was seen), its contact angles beta
    and centroid; `reason` says why a frame was not found."""

    timestamp: Time
    seq: int
    found: bool
    marker_found: bool
    theta_deg: float
    turned_deg: float
    beta_left_deg: float
    beta_right_deg: float
    centroid_x_mm: float
    centroid_y_mm: float
    contact_left_y_mm: float
    contact_right_y_mm: float
    processing_ms: float
    reason: str


class TruthSignal(msgspec.Struct):
    """The simulator's ground truth of one frame (sim.truth): the true rotation (raw, and
    turned since the first frame), position, contacts and the trial's status."""

    timestamp: Time
    seq: int
    theta_deg: float
    turned_deg: float
    x_mm: float
    y_mm: float
    contact_left: bool
    contact_right: bool
    status: str
    sim_time_s: float


class HandSignal(msgspec.Struct):
    """What the motors report (hand.state): finger positions and their width (the
    distance between the belt surfaces), finger and measured belt velocities."""

    timestamp: Time
    seq: int
    finger_left_mm: float
    finger_right_mm: float
    width_mm: float
    finger_left_mm_s: float
    finger_right_mm_s: float
    belt_left_mm_s: float
    belt_right_mm_s: float
    torque_enabled: bool
    healthy: bool


class CommandSignal(msgspec.Struct):
    """What the controller commanded for one frame (control.command): finger and belt
    velocities, the method and the phase."""

    timestamp: Time
    seq: int
    finger_left_mm_s: float
    finger_right_mm_s: float
    belt_left_mm_s: float
    belt_right_mm_s: float
    method: str
    phase: str


class ControllerSignal(msgspec.Struct):
    """The controller's state for one frame (control.state, the paper's eqs. (1)-(11)):
    its phase (as text, and as its index in the phases list, -1 for another, for a
    plot), the step's limits and the chosen rotation."""

    timestamp: Time
    seq: int
    method: str
    phase: str
    phase_index: int
    dt_s: float
    R_mm: float
    psi_deg: float
    phi_deg: float
    dtheta_max_deg: float
    dtheta_goal_deg: float
    dtheta_hat_deg: float
    dtheta_obs_deg: float
    delta_deflect_mm: float
    finger_disp_left_mm: float
    finger_disp_right_mm: float
    belt_disp_left_mm: float
    belt_disp_right_mm: float


class Turned:
    """The rotation since a run's first measurement (see the module docstring)."""

    def __init__(self) -> None:
        self.theta0_rad: float | None = None

    def __call__(self, theta_rad: float, measured: bool = True) -> float:
        if self.theta0_rad is None and measured and math.isfinite(theta_rad):
            self.theta0_rad = theta_rad
        return 0.0 if self.theta0_rad is None else _deg(theta_rad - self.theta0_rad)


def perception_signal(obs: ObjectObservation, turned: Turned) -> PerceptionSignal:
    measured = obs.found and obs.marker_found
    return PerceptionSignal(
        timestamp=_time(obs.header.stamp_ns),
        seq=obs.header.seq,
        found=obs.found,
        marker_found=obs.marker_found,
        theta_deg=_deg(obs.theta_rad),
        turned_deg=turned(obs.theta_rad, measured),
        beta_left_deg=_deg(obs.beta_left_rad),
        beta_right_deg=_deg(obs.beta_right_rad),
        centroid_x_mm=obs.centroid_mm[0],
        centroid_y_mm=obs.centroid_mm[1],
        contact_left_y_mm=obs.contact_left_mm[1],
        contact_right_y_mm=obs.contact_right_mm[1],
        processing_ms=obs.processing_ms,
        reason=obs.reason,
    )


def truth_signal(t: SimTruth, turned: Turned) -> TruthSignal:
    return TruthSignal(
        timestamp=_time(t.header.stamp_ns),
        seq=t.header.seq,
        theta_deg=_deg(t.theta_rad),
        turned_deg=turned(t.theta_rad),
        x_mm=t.x_mm,
        y_mm=t.y_mm,
        contact_left=t.contact_left,
        contact_right=t.contact_right,
        status=t.status,
        sim_time_s=t.sim_time_s,
    )


def hand_signal(s: HandState) -> HandSignal:
    return HandSignal(
        timestamp=_time(s.header.stamp_ns),
        seq=s.header.seq,
        finger_left_mm=s.finger_pos_mm.left,
        finger_right_mm=s.finger_pos_mm.right,
        width_mm=s.finger_pos_mm.right - s.finger_pos_mm.left,
        finger_left_mm_s=s.finger_vel_mm_s.left,
        finger_right_mm_s=s.finger_vel_mm_s.right,
        belt_left_mm_s=s.belt_vel_mm_s.left,
        belt_right_mm_s=s.belt_vel_mm_s.right,
        torque_enabled=s.torque_enabled,
        healthy=s.healthy(),
    )


def command_signal(c: HandCommand) -> CommandSignal:
    return CommandSignal(
        timestamp=_time(c.header.stamp_ns),
        seq=c.header.seq,
        finger_left_mm_s=c.finger_vel_mm_s.left,
        finger_right_mm_s=c.finger_vel_mm_s.right,
        belt_left_mm_s=c.belt_vel_mm_s.left,
        belt_right_mm_s=c.belt_vel_mm_s.right,
        method=c.method,
        phase=c.phase,
    )


def controller_signal(s: ControllerState) -> ControllerSignal:
    return ControllerSignal(
        timestamp=_time(s.header.stamp_ns),
        seq=s.header.seq,
        method=s.method,
        phase=s.phase,
        phase_index=PHASES.index(s.phase) if s.phase in PHASES else -1,
        dt_s=s.dt_s,
        R_mm=s.R_mm,
        psi_deg=_deg(s.psi_rad),
        phi_deg=_deg(s.phi_rad),
        dtheta_max_deg=_deg(s.dtheta_max_rad),
        dtheta_goal_deg=_deg(s.dtheta_goal_rad),
        dtheta_hat_deg=_deg(s.dtheta_hat_rad),
        dtheta_obs_deg=_deg(s.dtheta_obs_rad),
        delta_deflect_mm=s.delta_deflect_mm,
        finger_disp_left_mm=s.finger_disp_mm.left,
        finger_disp_right_mm=s.finger_disp_mm.right,
        belt_disp_left_mm=s.belt_disp_mm.left,
        belt_disp_right_mm=s.belt_disp_mm.right,
    )

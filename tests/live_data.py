"""Bus messages of a short run for the live view's tests: synthetic camera frames, the
observations perception makes of them, and a controller state, hand state, command and
ground truth per frame (test plumbing, not a test)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import msgspec

from beltgrip.hand import load_hand
from beltgrip.perception import synthetic as syn
from beltgrip.perception.pipeline import Perception
from beltgrip.schemas.messages import (
    LR,
    CameraInfo,
    ControllerState,
    HandCommand,
    HandState,
    Header,
    Image,
    ObjectObservation,
    SimTruth,
)


@dataclass(frozen=True)
class Frame:
    image: Image
    obs: ObjectObservation
    ctrl: ControllerState
    state: HandState
    cmd: HandCommand
    truth: SimTruth

    def messages(self) -> tuple[tuple[str, msgspec.Struct], ...]:
        """The frame's messages after its image, by topic, in the order the loop sends
        them: observation, controller state, hand state, command, truth."""
        return (
            ("perception.object", self.obs),
            ("control.state", self.ctrl),
            ("hand.state", self.state),
            ("control.command", self.cmd),
            ("sim.truth", self.truth),
        )


@lru_cache(maxsize=1)
def run(n: int = 6) -> tuple[CameraInfo, tuple[Frame, ...]]:
    hand = load_hand()
    perception = Perception(None, hand)
    frames = []
    info = None
    for k in range(n):
        d = syn.draw(hand, syn.l_shape(), theta=math.radians(5.0 * k), marker=(-6, -6), seq=k)
        info = d.info
        obs = perception.step(d.image, d.info)
        h = d.image.header
        ctrl = ControllerState(
            header=h,
            method="proposed",
            phase="rotating" if k < n - 1 else "goal_reached",
            dtheta_hat_rad=math.radians(0.5),
            predicted_contour_mm=[(x + 0.5, y) for x, y in obs.contour_mm],
            predicted_contact_left_mm=obs.contact_left_mm,
            predicted_contact_right_mm=obs.contact_right_mm,
            predicted_centroid_mm=obs.centroid_mm,
            finger_disp_mm=LR(0.1, -0.1),
        )
        state = HandState(
            header=Header(seq=k, stamp_ns=h.stamp_ns + 1000, frame_id="hand"),
            finger_pos_mm=LR(-21.0 + 0.1 * k, 20.5 - 0.1 * k),
            finger_vel_mm_s=LR(0.5, -0.5),
            belt_pos_mm=LR(float(k), -float(k)),
            belt_vel_mm_s=LR(8.0 + k, -8.0 - k),
            current_ma=[10.0] * 4,
            hw_error=[0] * 4,
            torque_enabled=True,
        )
        cmd = HandCommand(
            header=h,
            finger_vel_mm_s=LR(0.4, -0.4),
            belt_vel_mm_s=LR(9.0, -9.0),
            deadline_ns=h.stamp_ns + 10**8,
            method="proposed",
            phase=ctrl.phase,
        )
        truth = SimTruth(
            header=h,
            x_mm=0.0,
            y_mm=-41.0,
            theta_rad=1.0 + math.radians(5.0 * k),
            status="running",
            contact_left=True,
            contact_right=True,
            sim_time_s=0.02 * k,
            object_name="l",
        )
        frames.append(Frame(d.image, obs, ctrl, state, cmd, truth))
    assert info is not None
    return info, tuple(frames)

"""Unit conversions between the hand's mm, mm/s and the motor's control-table units.

Every factor comes from the hand configuration (pipelines/hand.toml): pulses per
revolution, the 0.229 rpm velocity unit, the 214.577 rev/min^2 acceleration unit, the
lead-screw lead (fingers) and the drive-pulley radius (belts), and each motor's direction.

A *joint* here is what one motor moves: a finger carriage (mm along X per revolution =
lead) or a belt surface (mm along Y per revolution = 2 pi r). `direction` +1 means a
positive motor rotation moves the joint toward the hand frame's +X / +Y.

Finger zero: a finger's X is counted from its fully open stop (X = -max_width/2 for the
left, +max_width/2 for the right). Where the encoder reads at that stop is this hand's,
measured by `beltgrip calibrate fingers` (beltgrip/calibration/fingers.py) and passed in
as `finger_zero_pulses`; without a calibration, pulse 0 is taken to be the open stop
(the bridge's node says so at start).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from beltgrip.hand import HandConfig


def to_signed(value: int, size: int) -> int:
    """Read an unsigned `size`-byte value (as dynamixel_sdk returns it) as two's complement."""
    bits = 8 * size
    value &= (1 << bits) - 1
    return value - (1 << bits) if value >= 1 << (bits - 1) else value


def to_unsigned(value: int, size: int) -> int:
    """Two's complement bytes of a signed value, as an unsigned int the SDK can pack."""
    bits = 8 * size
    if not -(1 << (bits - 1)) <= value < (1 << bits):
        raise ValueError(f"{value} does not fit {size} bytes")
    return value & ((1 << bits) - 1)


@dataclass(frozen=True)
class Joint:
    """Conversions for one motor: `mm_per_rev` of joint travel, direction, zero offset.

    `zero_mm` is the joint position (hand frame) at motor pulse `zero_pulses`.
    """

    role: str
    dxl_id: int
    mm_per_rev: float
    direction: int
    zero_mm: float
    pulses_per_rev: int
    velocity_unit_rpm: float
    acceleration_unit_rpm_min: float
    zero_pulses: int = 0

    # positions -------------------------------------------------------------------------
    def pulses_to_mm(self, pulses: int | float) -> float:
        p = pulses - self.zero_pulses
        return self.zero_mm + self.direction * p * self.mm_per_rev / self.pulses_per_rev

    def mm_to_pulses(self, mm: float) -> int:
        p = self.direction * (mm - self.zero_mm) * self.pulses_per_rev / self.mm_per_rev
        return self.zero_pulses + round(p)

    # velocities ------------------------------------------------------------------------
    def mm_s_per_unit(self) -> float:
        """Joint speed of one velocity unit (0.229 rpm)."""
        return self.velocity_unit_rpm / 60.0 * self.mm_per_rev

    def vel_units_to_mm_s(self, units: int) -> float:
        return self.direction * units * self.mm_s_per_unit()

    def mm_s_to_vel_units(self, mm_s: float) -> int:
        return round(self.direction * mm_s / self.mm_s_per_unit())

    def speed_to_profile_units(self, mm_s: float) -> int:
        """Magnitude of a speed as Profile Velocity units, at least 1 (0 means unlimited)."""
        return max(1, math.ceil(abs(mm_s) / self.mm_s_per_unit()))

    # accelerations ---------------------------------------------------------------------
    def mm_s2_to_acc_units(self, mm_s2: float) -> int:
        """Profile Acceleration units (214.577 rev/min^2) for a joint acceleration, at
        least 1 (0 means unlimited, which the bridge never wants)."""
        rev_min2 = abs(mm_s2) / self.mm_per_rev * 3600.0
        return max(1, round(rev_min2 / self.acceleration_unit_rpm_min))

    def acc_units_to_mm_s2(self, units: int) -> float:
        return units * self.acceleration_unit_rpm_min / 3600.0 * self.mm_per_rev


ROLES = ("finger_left", "finger_right", "belt_left", "belt_right")


def joints(hand: HandConfig, finger_zero_pulses: dict[str, int] | None = None) -> dict[str, Joint]:
    """The four joints in HandState order, built from the hand file; `finger_zero_pulses`:
    each finger's encoder reading at its open stop (a calibration), else 0."""
    m = hand.motor
    half = hand.geometry.max_width_mm / 2.0
    belt_mm_per_rev = 2.0 * math.pi * hand.belt.drive_radius_mm
    out = {}
    for role, mid in hand.motors.by_role().items():
        finger = role.startswith("finger")
        zero = (-half if role == "finger_left" else half) if finger else 0.0
        out[role] = Joint(
            role=role,
            dxl_id=mid.id,
            mm_per_rev=hand.finger.lead_mm if finger else belt_mm_per_rev,
            direction=mid.direction,
            zero_mm=zero,
            pulses_per_rev=m.pulses_per_rev,
            velocity_unit_rpm=m.velocity_unit_rpm,
            acceleration_unit_rpm_min=m.acceleration_unit_rpm_min,
            zero_pulses=(finger_zero_pulses or {}).get(role, 0),
        )
    return out


def finger_current_limit_ma(hand: HandConfig) -> float:
    """Motor current that produces the configured finger force through the lead screw.

    Lead-screw statics: F = 2 pi eta tau / lead, tau = k_t I, so
    I = F lead / (2 pi eta k_t). With the hand file's 10 N, 4 mm, eta 0.35,
    k_t 0.35 N m/A this is about 52 mA.
    """
    f = hand.finger
    torque_nm = f.force_limit_n * (f.lead_mm / 1000.0) / (2.0 * math.pi * f.screw_efficiency)
    return torque_nm / hand.motor.torque_constant_nm_per_a * 1000.0


def ma_to_current_units(hand: HandConfig, ma: float) -> int:
    return max(1, math.floor(ma / hand.motor.current_unit_ma))

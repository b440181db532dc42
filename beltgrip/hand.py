"""The hand configuration (pipelines/hand.toml), typed and validated.

One file, read by the simulator, the controller's dynamic limits and the motor bridge.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Literal, TypeVar

import msgspec

from beltgrip.dynamixel.control_table import BAUD_RATES

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_HAND_FILE = REPO_ROOT / "pipelines" / "hand.toml"


_T = TypeVar("_T")


class ConfigError(ValueError):
    """A configuration file that cannot be used; the message names the file and field."""


class _S(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    pass


class Geometry(_S):
    max_width_mm: float
    min_width_mm: float
    belt_length_mm: float
    belt_width_mm: float
    belt_thickness_mm: float
    belt_top_y_mm: float
    object_thickness_mm: float

    @property
    def belt_mid_y_mm(self) -> float:
        return self.belt_top_y_mm - self.belt_length_mm / 2

    @property
    def face_z_mm(self) -> float:
        """Z of the object's visible face: hand Z = 0 is the belts' mid-plane, where the
        object's 20 mm thickness is centred."""
        return self.object_thickness_mm / 2


class BeltRubber(_S):
    youngs_modulus_mpa: float
    friction_on_pla: float
    max_deflection_mm: float


class Finger(_S):
    lead_mm: float
    screw_efficiency: float
    max_vel_mm_s: float
    max_acc_mm_s2: float
    force_limit_n: float
    carriage_mass_g: float


class Belt(_S):
    drive_radius_mm: float
    max_vel_mm_s: float
    max_acc_mm_s2: float


class Motor(_S):
    model_number: int
    pulses_per_rev: int
    velocity_unit_rpm: float
    acceleration_unit_rpm_min: float
    current_unit_ma: float
    torque_constant_nm_per_a: float
    velocity_limit: int


class MotorId(_S):
    id: int
    direction: Literal[1, -1]


class Motors(_S):
    port: str
    baud: int
    finger_left: MotorId
    finger_right: MotorId
    belt_left: MotorId
    belt_right: MotorId
    shutdown_torque: Literal["hold", "release"]
    command_timeout_ms: float

    def by_role(self) -> dict[str, MotorId]:
        """Motors in the order of HandState's lists."""
        return {
            "finger_left": self.finger_left,
            "finger_right": self.finger_right,
            "belt_left": self.belt_left,
            "belt_right": self.belt_right,
        }


class Camera(_S):
    width: int
    height: int
    fps: int
    fx: float
    fy: float
    cx: float
    cy: float
    distance_mm: float
    axis_y_mm: float

    @property
    def bgr8_bytes(self) -> int:
        """The size of one colour frame as the camera sends it (bgr8, no row padding):
        what the bus benches put in place of a frame."""
        return self.width * self.height * 3


class HandConfig(_S):
    geometry: Geometry
    belt_rubber: BeltRubber
    finger: Finger
    belt: Belt
    motor: Motor
    motors: Motors
    camera: Camera


def expand_path(path: str | Path, base: Path | None = None) -> Path:
    """`~` expanded; a relative path taken from `base` (a pipeline file's folder)."""
    p = Path(os.path.expanduser(str(path)))
    return p if p.is_absolute() or base is None else (base / p)


def load_toml_as(path: Path, kind: type[_T], missing: str) -> _T:
    """A TOML file validated as `kind`; ConfigError naming the file and what is wrong (the
    file absent: `missing`, e.g. "no such hand file")."""
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: {missing}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    try:
        return msgspec.convert(raw, kind)
    except msgspec.ValidationError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def load_hand(path: str | Path | None = None) -> HandConfig:
    """Read and validate a hand file; errors name the file and the bad field."""
    p = Path(path) if path else DEFAULT_HAND_FILE
    cfg = load_toml_as(p, HandConfig, "no such hand file")
    ids = [m.id for m in cfg.motors.by_role().values()]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{p}: motors: two motors have the same ID ({ids})")
    if cfg.motors.baud not in BAUD_RATES.values():
        speeds = ", ".join(map(str, BAUD_RATES.values()))
        raise ConfigError(f"{p}: motors.baud {cfg.motors.baud} is not an XL330 speed ({speeds})")
    g = cfg.geometry
    if not 0 <= g.min_width_mm < g.max_width_mm:
        raise ConfigError(f"{p}: geometry.min_width_mm must be in [0, max_width_mm)")
    return cfg

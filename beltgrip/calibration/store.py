"""The calibration file of one hand: what `beltgrip calibrate` measured, in one TOML file.

Why a file of its own, outside the repository: the hand file (pipelines/hand.toml) says
what a hand of this design is; the calibration says where this one hand's parts ended up
(a finger's zero is wherever its lead screw stopped, the camera sits a few millimetres and
degrees off its nominal mount). It belongs to the machine, like a camera's serial, not to
the code. A pipeline names it (`calibration = "~/.config/beltgrip/hand0.toml"`, relative
paths from the pipeline file); `beltgrip calibrate` writes it, section by section, and
every reader says at start whether it found one.

Sections (each optional, each written by one `calibrate` verb):
- `[fingers]`: per finger, the encoder reading at its open stop (the hand frame's
  X = -+max_width/2) and at the closed end (a gauge block or the other finger), and the
  stroke in mm. The readings hold while the motors stay powered: an XL330 forgets its
  turn count at a power cycle or reboot (see fingers.py, HOMED_MARK).
- `[camera]`: the 4x4 camera -> hand transform, the target's reprojection error, the
  serial of the camera it was made with.
- `[colours.<object>]`: the HSV ranges of one object, for perception's colour mode.
"""

from __future__ import annotations

import datetime
import os
import tomllib
from pathlib import Path
from typing import Any

import msgspec

from beltgrip import toml_text
from beltgrip.hand import load_toml_as
from beltgrip.perception.segmentation import HsvRange


class _S(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    pass


class FingerCalibration(_S):
    """One finger's homing: encoder readings (Present Position, pulses) at its two ends."""

    open_pulses: int  # at the open stop: X = -max_width/2 (left), +max_width/2 (right)
    closed_pulses: int  # against the gauge block (or the other finger)
    stroke_mm: float  # |closed - open| through the lead screw


class Fingers(_S):
    made: str  # ISO time, UTC
    gauge_mm: float  # the width at the closed end (0: the fingers met)
    current_ma: float  # the current limit the homing pushed with
    # The closed width that the open stops and the hand file's lead predict, minus the
    # gauge: what the lead or max_width of the hand file is off by (0 on a perfect hand).
    width_error_mm: float
    finger_left: FingerCalibration
    finger_right: FingerCalibration

    def by_role(self) -> dict[str, FingerCalibration]:
        return {"finger_left": self.finger_left, "finger_right": self.finger_right}


class CameraCalibration(_S):
    made: str
    serial: str  # the camera's serial number ("" when unknown, e.g. a simulator)
    T_hand_camera: list[float]  # row-major 4x4, camera -> hand, mm (as CameraInfo's)
    reprojection_px: float  # RMS over the target's corners
    views: int  # frames the estimate averaged
    target: str  # what was seen, e.g. "ChArUco 5x5, 6 mm squares, DICT_4X4_50"

    def __post_init__(self) -> None:
        if len(self.T_hand_camera) != 16:
            raise ValueError("camera.T_hand_camera must have 16 numbers (a row-major 4x4)")


class ColourCalibration(_S):
    made: str
    object_hsv: list[HsvRange]
    frames: int  # frames sampled


class Calibration(_S):
    hand: str = ""  # the pipeline namespace it was made for, for the reader's messages
    fingers: Fingers | None = None
    camera: CameraCalibration | None = None
    colours: dict[str, ColourCalibration] = {}


def now_iso() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def for_node(path: Path | None) -> tuple[Calibration | None, str]:
    """The calibration a node starts with, and the line it logs about it: which file, or
    why there is none (no file named by the pipeline, a file not made yet). A file that
    exists but cannot be read raises ConfigError: a broken calibration is not silently
    replaced by the nominal values."""
    if path is None:
        return None, "no calibration file in the pipeline"
    if not path.exists():
        return None, f"no calibration at {path} (make it: beltgrip calibrate fingers, camera)"
    cal = load_calibration(path)
    parts = [n for n in ("fingers", "camera") if getattr(cal, n) is not None]
    parts += [f"colours of {', '.join(cal.colours)}"] if cal.colours else []
    return cal, f"calibration {path}: {', '.join(parts) or 'empty'}"


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration file; errors name the file and the bad field."""
    missing = "no such calibration file (make one: beltgrip calibrate)"
    return load_toml_as(Path(path), Calibration, missing)


def _drop_none(tree: Any) -> Any:
    if isinstance(tree, dict):
        return {k: _drop_none(v) for k, v in tree.items() if v is not None}
    if isinstance(tree, list):
        return [_drop_none(v) for v in tree]
    return tree


def to_toml(cal: Calibration) -> str:
    head = (
        "# A hand's calibration, written by `beltgrip calibrate` (beltgrip/calibration/"
        "store.py).\n# Edit by re-running the verb, not by hand: each section is replaced "
        "whole.\n"
    )
    return head + toml_text.tables(_drop_none(msgspec.to_builtins(cal)))


def save_calibration(path: str | Path, cal: Calibration) -> None:
    """Write atomically (a reader never sees half a file); the folder is made if needed."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = to_toml(cal)
    msgspec.convert(tomllib.loads(text), Calibration)  # what is written reads back
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, p)


def update_calibration(path: str | Path, hand: str = "", **sections: Any) -> Calibration:
    """Replace the given sections (fingers=, camera=, colours=) of the file at `path`,
    keeping the others; a missing file is started. Returns what was written."""
    p = Path(path)
    cal = load_calibration(p) if p.exists() else Calibration(hand=hand)
    if "colours" in sections:
        sections["colours"] = {**cal.colours, **sections["colours"]}
    cal = msgspec.structs.replace(cal, **({"hand": hand} if hand else {}), **sections)
    save_calibration(p, cal)
    return cal

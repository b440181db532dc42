"""The calibration: present, with the parts the hand needs, made with this hand's camera."""

from __future__ import annotations

from pathlib import Path

from beltgrip.calibration.store import load_calibration
from beltgrip.doctor.check import Check
from beltgrip.hand import ConfigError


def check_calibration(path: Path | None, camera_serial: str, namespace: str) -> list[Check]:
    """`camera_serial`: the connected camera's ("" when not checked or none)."""
    if path is None:
        return [
            Check(
                "calibration",
                False,
                "the pipeline names no calibration file",
                'add calibration = "~/.config/beltgrip/hand0.toml" to the pipeline',
            )
        ]
    if not path.exists():
        return [
            Check(
                "calibration",
                False,
                f"{path} does not exist",
                "beltgrip calibrate fingers, then beltgrip calibrate camera",
            )
        ]
    try:
        cal = load_calibration(path)
    except ConfigError as exc:
        return [Check("calibration", False, str(exc), "re-run beltgrip calibrate")]
    out = [Check("calibration", True, f"{path}")]
    if cal.hand and cal.hand != namespace:
        out.append(
            Check(
                "calibration: hand",
                False,
                f"made for {cal.hand!r}, this pipeline is {namespace!r}",
                "point the pipeline at that hand's file",
            )
        )
    out.append(
        Check(
            "calibration: fingers",
            cal.fingers is not None,
            f"made {cal.fingers.made}, width error {cal.fingers.width_error_mm:+.2f} mm"
            if cal.fingers
            else "missing",
            "beltgrip calibrate fingers",
        )
    )
    if cal.camera is None:
        out.append(Check("calibration: camera", False, "missing", "beltgrip calibrate camera"))
    else:
        c = cal.camera
        same = not camera_serial or not c.serial or c.serial == camera_serial
        detail = f"made {c.made} with camera {c.serial or '?'}, {c.reprojection_px:.2f} px"
        if not same:
            detail += f"; the camera connected is {camera_serial}"
        out.append(
            Check(
                "calibration: camera", same, detail, "a different camera: beltgrip calibrate camera"
            )
        )
    return out

"""`beltgrip calibrate colour`'s measurement on simulator frames: the range read off the
object that the automatic mode finds lets the colour mode find the same object, and a
perception node given `colour_of` takes it from the calibration file."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import BusCamera

from beltgrip.calibration.colour import ColourError, hsv_range, object_pixels
from beltgrip.calibration.store import (
    Calibration,
    ColourCalibration,
    load_calibration,
    now_iso,
    save_calibration,
)
from beltgrip.hand import ConfigError, load_hand
from beltgrip.nodes.perception import Params, calibrated_colours
from beltgrip.perception.pipeline import Perception, PerceptionParams
from beltgrip.perception.segmentation import HsvRange, hsv_mask
from beltgrip.sim.objects import sample
from beltgrip.sim.simulator import SimParams, Simulator

HAND = load_hand()


def frames(color_bgr: tuple[int, int, int], n: int = 3) -> tuple[list, object]:
    """`n` noisy frames of the large square in `color_bgr` (the simulator's renderer)."""
    obj = dataclasses.replace(sample("square"), color_bgr=color_bgr)
    sim = Simulator(HAND, obj, SimParams(noise_sigma=3.0), seed=1)
    return [sim.render()[0] for _ in range(n)], sim.camera_info()


def measured(color_bgr: tuple[int, int, int]) -> tuple[HsvRange, list, object]:
    imgs, info = frames(color_bgr)
    auto = Perception(PerceptionParams(mode="auto"), HAND)
    px = []
    for img in imgs:
        obs = auto.step(img, info)
        assert obs.found, obs.reason
        bgr = np.frombuffer(img.data, np.uint8).reshape(img.height, img.width, 3)
        px.append(object_pixels(bgr, obs.contour_px, PerceptionParams().marker_hsv))
    return hsv_range(np.concatenate(px)), imgs, info


def hsv_of(bgr: tuple[int, int, int]) -> np.ndarray:
    return cv2.cvtColor(np.uint8([[bgr]]), cv2.COLOR_BGR2HSV)


@pytest.mark.parametrize("color", [(0, 110, 245), (40, 30, 215)])  # orange; red across hue 0
def test_the_range_read_off_the_object_finds_it_in_colour_mode(color) -> None:  # noqa: ANN001
    rng, imgs, info = measured(color)
    assert hsv_mask(hsv_of(color), [rng])[0, 0] == 255  # the object's own colour is inside
    for other in ((200, 70, 10), (30, 30, 30), (150, 150, 150), (215, 215, 215)):
        assert hsv_mask(hsv_of(other), [rng])[0, 0] == 0, other  # marker, belts, frames, bg
    # the same object as with the ranges given by hand (the paper's way; the default ones
    # span every saturated colour but the marker's)
    by_hand = Perception(PerceptionParams(mode="color"), HAND).step(imgs[0], info)
    col = Perception(PerceptionParams(mode="color", object_hsv=[rng]), HAND).step(imgs[0], info)
    assert col.found, col.reason
    mm_px = HAND.camera.distance_mm / HAND.camera.fx  # one pixel on the face, ~0.16 mm
    assert col.centroid_mm == pytest.approx(by_hand.centroid_mm, abs=mm_px / 4)
    assert col.contact_left_mm == pytest.approx(by_hand.contact_left_mm, abs=mm_px)
    assert col.contact_right_mm == pytest.approx(by_hand.contact_right_mm, abs=mm_px)


def test_red_wraps_through_hue_zero() -> None:
    rng, _, _ = measured((40, 30, 215))
    assert rng.lo[0] > rng.hi[0]  # one range, wrapping: lo.h in the 170s, hi.h a few


def test_no_object_or_many_colours_is_refused() -> None:
    with pytest.raises(ColourError, match="fewer than"):
        hsv_range(np.zeros((10, 3), np.uint8))
    rainbow = np.stack(
        [np.arange(0, 180, dtype=np.uint8).repeat(20)] + [np.full(3600, 200, np.uint8)] * 2, 1
    )
    with pytest.raises(ColourError, match="not one colour"):
        hsv_range(rainbow)


def test_perception_takes_colour_of_from_the_calibration(tmp_path: Path) -> None:
    rng = HsvRange((5, 100, 100), (20, 255, 255))
    path = tmp_path / "cal.toml"
    save_calibration(path, Calibration(colours={"square": ColourCalibration(now_iso(), [rng], 3)}))
    p = calibrated_colours(Params(mode="auto", colour_of="square"), path)
    assert p.mode == "color" and p.object_hsv == [rng]
    assert calibrated_colours(Params(), path) == Params()  # colour_of unset: unchanged
    with pytest.raises(ConfigError, match="no colours for 'knob'.*it has: square"):
        calibrated_colours(Params(colour_of="knob"), path)
    with pytest.raises(ConfigError, match="no calibration at"):
        calibrated_colours(Params(colour_of="square"), tmp_path / "missing.toml")


# -- the command, against a bus with a camera of simulated frames ---------------------------
def SimCamera(port: int) -> BusCamera:  # noqa: N802 - reads as the camera it stands for
    """The simulator's square (orange) on the bus, as capture publishes frames."""
    imgs, info = frames((0, 110, 245), n=4)
    bgr = [np.frombuffer(i.data, np.uint8).reshape(i.height, i.width, 3) for i in imgs]
    return BusCamera(port, bgr, info)


def test_the_command_stores_the_objects_range_in_the_pipelines_file(
    calibration_bus, tmp_path
) -> None:  # noqa: ANN001
    pipeline, port = calibration_bus
    with SimCamera(port):
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "beltgrip.cli",
                "calibrate",
                "colour",
                "--pipeline",
                str(pipeline),
                "--object",
                "square",
                "--frames",
                "5",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert r.returncode == 0, r.stdout + r.stderr
    cal = load_calibration(tmp_path / "cal.toml")
    (rng,) = cal.colours["square"].object_hsv
    assert cal.colours["square"].frames == 5
    assert hsv_mask(hsv_of((0, 110, 245)), [rng])[0, 0] == 255
    assert hsv_mask(hsv_of((200, 70, 10)), [rng])[0, 0] == 0  # not the marker
    assert 'colour_of = "square"' in r.stdout

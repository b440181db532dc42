"""Sample an object's colour range from live frames, for perception's colour mode.

With the object held in the hand and the pipeline running (the capture node, or the
simulator), this takes --frames colour frames from the bus, finds the object in each
with perception's automatic mode (no colour needed), reads the HSV range of its inner
pixels (its edge and the marker left out: beltgrip/calibration/colour.py) and stores it
in the calibration file under the object's name. Perception uses it with
`colour_of = "NAME"` in its params; the automatic mode stays the default.
Turn the object (or let the demo turn it) while sampling, so the range covers its
faces under the hand's light.

Examples:
  beltgrip calibrate colour --pipeline pipelines/robot.toml --object square
  beltgrip calibrate colour --connect tcp/127.0.0.1:7447 --object knob --file /tmp/cal.toml
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from beltgrip.commands._calibrate_common import calibration_file
from beltgrip.recording.cli_common import add_bus_arguments, bus_from_args

PIXELS_PER_FRAME = 20_000  # at most, evenly spaced: 30 frames stay a few MB


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    parser.add_argument("--object", required=True, help="the object's name (a key of [colours])")
    parser.add_argument("--frames", type=int, default=30, help="frames to sample (30)")
    parser.add_argument("--timeout-s", type=float, default=20.0, help="to collect them (20)")
    parser.add_argument("--file", metavar="PATH", help="calibration file (default: the pipeline's)")
    parser.add_argument("--dry-run", action="store_true", help="measure and print, write nothing")


def main(args: argparse.Namespace) -> int:
    from beltgrip.calibration import store
    from beltgrip.calibration.bus_frames import FramesError, collect_frames
    from beltgrip.calibration.colour import ColourError, hsv_range, object_pixels
    from beltgrip.capture.frames import color_image
    from beltgrip.hand import ConfigError, load_hand
    from beltgrip.perception.pipeline import Perception, PerceptionParams
    from beltgrip.schemas.messages import CameraInfo, Header

    if args.frames < 1 or not args.timeout_s > 0:
        raise ConfigError("--frames must be >= 1 and --timeout-s > 0")
    if not args.object.replace("_", "").replace("-", "").isalnum():
        raise ConfigError(f"--object {args.object!r}: a name is letters, digits, - and _")
    choice = bus_from_args(args)
    path = None if args.dry_run else calibration_file(args.file, choice.pipeline_file)
    params = PerceptionParams(mode="auto")
    perception = Perception(params, choice.hand or load_hand())
    samples: list[np.ndarray] = []

    def accept(bgr: np.ndarray, info: CameraInfo) -> str | None:
        obs = perception.step(color_image(Header(seq=len(samples), stamp_ns=0), bgr), info)
        if not obs.found:
            return f"object not found: {obs.reason}"
        try:
            px = object_pixels(bgr, obs.contour_px, params.marker_hsv)
        except ColourError as exc:
            return str(exc)
        step = max(1, len(px) // PIXELS_PER_FRAME)
        samples.append(px[::step])
        return None

    try:
        collect_frames(choice.bus, choice.namespace, args.frames, args.timeout_s, accept)
        rng = hsv_range(np.concatenate(samples))
    except (FramesError, ColourError) as exc:
        print(f"beltgrip calibrate colour: {exc}", file=sys.stderr)
        return 1
    n_px = sum(len(s) for s in samples)
    print(f"{args.object}: HSV {rng.lo} .. {rng.hi} from {n_px} pixels of {len(samples)} frames")
    if path is None:
        print("dry run: nothing written")
        return 0
    entry = store.ColourCalibration(made=store.now_iso(), object_hsv=[rng], frames=len(samples))
    try:
        store.update_calibration(path, hand=choice.namespace, colours={args.object: entry})
    except OSError as exc:
        raise ConfigError(f"{path}: cannot write the calibration: {exc}") from None
    print(f'wrote [colours.{args.object}] of {path}; use it with colour_of = "{args.object}"')
    return 0

"""The camera's pose in the hand, from a printed ChArUco target at a known place.

Needs the pipeline's camera running (the capture node, or a simulator) on its bus and the
target at its known place, still, in view:
- print it: `--write-target target.pdf` (or .png) writes a ChArUco board of 9 x 7 squares
  of 5.5 mm (49.5 x 38.5 mm, DICT_4X4_50) on a 55.5 x 44.5 mm card; print at 100 %
  and measure 5 squares with calipers: pass the measured size with --square-mm;
- `--placement face` (default): glued on the face of a block gripped like an object
  (20 mm thick along Z, face at hand Z = 10 mm), the board centred between the fingers and
  on the belts' mid-height (Y = -41 mm), its printed top edge up;
- `--placement belts`: the card laid across both belts' front edges (Z = 15 mm), centred;
- anywhere else: --board-x-mm/--board-y-mm/--board-z-mm/--board-yaw-deg (its centre).

It collects --frames frames of camera.color with camera.info, solves the board's pose
with the camera's own intrinsics and distortion, and prints the transform, how far it is
from the hand file's nominal pose and the RMS reprojection error; then writes the
`[camera]` section of the calibration file (the pipeline's `calibration`, or --file),
which the capture node uses from its next start instead of the nominal pose.

Examples:
  beltgrip calibrate camera --write-target target.pdf
  beltgrip calibrate camera --pipeline pipelines/robot.toml
  beltgrip calibrate camera --pipeline pipelines/robot.toml --placement belts --square-mm 5.52
  beltgrip calibrate camera --connect tcp/192.168.10.2:7447 --file ~/.config/beltgrip/hand0.toml

Exit status: 0 when measured and written (or the target written); 1 when it failed,
nothing written: no frames or camera info within --timeout-s, the target not found, a
reprojection error above --max-reprojection-px, or a pose further from nominal than
--max-offset-mm / --max-offset-deg (a wrong placement or target size); 2 for bad arguments
or files.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from beltgrip.calibration.camera import (
    Board,
    CameraEstimate,
    Placement,
    TargetError,
    belts_placement,
    board_image,
    calibrate,
    detect,
    difference,
    face_placement,
    pose_summary,
)
from beltgrip.commands._calibrate_common import calibration_file
from beltgrip.hand import ConfigError, HandConfig, expand_path, load_hand
from beltgrip.recording.cli_common import BusChoice, add_bus_arguments, bus_from_args
from beltgrip.schemas.messages import CameraInfo

_D = Board()  # the default target


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    g = parser.add_argument_group("the target")
    g.add_argument("--squares", default=_D.size_text, help=f"COLSxROWS ({_D.size_text})")
    g.add_argument(
        "--square-mm", type=float, default=_D.square_mm, help="printed square, measured (5.5)"
    )
    g.add_argument(
        "--marker-mm",
        type=float,
        default=None,
        help="printed marker side (default: 0.75 x the square, as --write-target prints)",
    )
    g.add_argument("--dictionary", default=_D.dictionary, help=f"ArUco ({_D.dictionary})")
    g.add_argument(
        "--write-target",
        metavar="FILE",
        help="write the printable target (.pdf at its true size, or .png) and exit",
    )
    g.add_argument("--dpi", type=int, default=600, help="of --write-target (600)")
    p = parser.add_argument_group("where the target is (its centre, hand frame, mm)")
    p.add_argument(
        "--placement",
        choices=["face", "belts"],
        default="face",
        help="face (default): on a gripped block's face; belts: across the belts' front edges",
    )
    for axis in ("x", "y", "z"):
        p.add_argument(f"--board-{axis}-mm", type=float, default=None, help="override")
    p.add_argument("--board-yaw-deg", type=float, default=0.0, help="turned about +Z (0)")
    m = parser.add_argument_group("the measurement")
    m.add_argument("--frames", type=int, default=10, help="views to average (10)")
    m.add_argument("--timeout-s", type=float, default=20.0, help="to collect them, in all (20)")
    m.add_argument("--min-corners", type=int, default=12, help="per view (12 of 48)")
    m.add_argument("--max-reprojection-px", type=float, default=1.0, help="refuse above (1.0)")
    m.add_argument("--max-offset-mm", type=float, default=10.0, help="from nominal (10)")
    m.add_argument("--max-offset-deg", type=float, default=10.0, help="from nominal (10)")
    o = parser.add_argument_group("the result")
    o.add_argument("--file", metavar="PATH", help="calibration file (default: the pipeline's)")
    o.add_argument(
        "--serial",
        default=None,
        help="the camera's serial for the file (default: the pipeline's capture node's "
        "`serial`, else unknown)",
    )
    o.add_argument("--dry-run", action="store_true", help="measure and print, write nothing")


def _board(args: argparse.Namespace) -> Board:
    try:
        cols, rows = (int(x) for x in args.squares.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--squares must be COLSxROWS, e.g. 9x7, got {args.squares!r}") from None
    marker = args.marker_mm if args.marker_mm is not None else 0.75 * args.square_mm
    try:
        return Board(cols, rows, args.square_mm, marker, args.dictionary)
    except TargetError as exc:
        raise ConfigError(str(exc)) from None


def _placement(args: argparse.Namespace, hand: HandConfig) -> Placement:
    base = face_placement(hand) if args.placement == "face" else belts_placement(hand)
    x, y, z = (
        base_v if v is None else v
        for v, base_v in (
            (args.board_x_mm, base.x_mm),
            (args.board_y_mm, base.y_mm),
            (args.board_z_mm, base.z_mm),
        )
    )
    return Placement(x, y, z, args.board_yaw_deg)


def write_target(path: Path, board: Board, dpi: int) -> None:
    """The board at `dpi`, its physical size in the file (a PDF page of the card's size, a
    PNG's resolution), so that printing at 100 % gives the board's square size."""
    from PIL import Image as PILImage

    if not 72 <= dpi <= 2400:
        raise ConfigError(f"--dpi must be within 72-2400, got {dpi}")
    img = PILImage.fromarray(board_image(board, dpi / 25.4))
    try:
        if path.suffix.lower() == ".pdf":
            img.save(path, "PDF", resolution=float(dpi))
        else:
            img.save(path, dpi=(dpi, dpi))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot write the target: {exc}") from None


def _collect(
    args: argparse.Namespace, choice: BusChoice, board: Board
) -> tuple[list[np.ndarray], CameraInfo]:
    """--frames colour frames in which the target is found, with their CameraInfo (the
    shared collector: the newest frame each time, a deadline); FramesError otherwise."""
    from beltgrip.calibration.bus_frames import collect_frames

    def accept(bgr: np.ndarray, _info: CameraInfo) -> str | None:
        try:
            detect(board, bgr, args.min_corners)
        except TargetError as exc:
            return str(exc)
        return None

    return collect_frames(choice.bus, choice.namespace, args.frames, args.timeout_s, accept)


def _serial(args: argparse.Namespace, choice: BusChoice) -> str:
    """--serial, else the pipeline's capture node's `serial` setting, else "" (unknown):
    the camera info on the bus does not carry it."""
    if args.serial is not None:
        return args.serial
    if choice.pipeline_file is None:
        return ""
    from beltgrip.pipeline import load_pipeline

    for node in load_pipeline(choice.pipeline_file).spec.nodes.values():
        if node.type == "capture" and node.params.get("serial"):
            return str(node.params["serial"])
    return ""


def _report(est: CameraEstimate, T_nominal: list[float], info: CameraInfo) -> None:
    T = est.T_hand_camera
    print(
        f"views: {est.views} ({est.corners} corners); reprojection {est.rms_px:.3f} px RMS, "
        f"{est.max_px:.3f} px max; views agree within {est.spread_mm:.3f} mm, "
        f"{est.spread_deg:.3f} deg"
    )
    if est.skipped:
        print(f"frames not used: {len(est.skipped)} ({est.skipped[0]})")
    print(f"camera centre in the hand: ({T[0, 3]:.2f}, {T[1, 3]:.2f}, {T[2, 3]:.2f}) mm")
    print(f"camera pose: {pose_summary(T, T_nominal)}")
    if not np.allclose(info.T_hand_camera, T_nominal):
        print(f"against the pose in use (camera.info): {pose_summary(T, info.T_hand_camera)}")
    rows = T.tolist()
    print("T_hand_camera (camera -> hand, mm):")
    for r in rows:
        print("  [" + ", ".join(f"{x: .6f}" for x in r) + "]")


def main(args: argparse.Namespace) -> int:
    from beltgrip.calibration import store
    from beltgrip.camera_model import T_hand_camera

    board = _board(args)
    if args.write_target:
        path = expand_path(args.write_target, Path.cwd())
        write_target(path, board, args.dpi)
        w, h = board.size_mm
        print(
            f"wrote {path}: {board.describe()}, the chessboard {w:g} x {h:g} mm on a card "
            f"{w + 6:g} x {h + 6:g} mm. Print at 100 % (no 'fit to page'), measure 5 squares "
            "and pass their size / 5 as --square-mm if it is not "
            f"{board.square_mm:g} mm"
        )
        return 0
    if args.frames < 1 or not args.timeout_s > 0 or args.min_corners < 4:
        raise ConfigError("--frames must be >= 1, --timeout-s > 0 and --min-corners >= 4")
    choice = bus_from_args(args)
    hand = choice.hand or load_hand()
    placement = _placement(args, hand)
    path = None if args.dry_run else calibration_file(args.file, choice.pipeline_file)
    serial = _serial(args, choice)
    print(f"target: {board.describe()}, {placement.describe()}", flush=True)
    from beltgrip.calibration.bus_frames import FramesError

    try:
        frames, info = _collect(args, choice, board)
        est = calibrate(frames, info, board, placement, min_corners=args.min_corners)
    except (FramesError, TargetError) as exc:
        print(f"beltgrip calibrate camera: {exc}", file=sys.stderr)
        return 1
    T_nominal = T_hand_camera(hand)
    _report(est, T_nominal, info)
    dt, deg = difference(est.T_hand_camera, np.asarray(T_nominal))
    refuse = []
    if est.rms_px > args.max_reprojection_px:
        refuse.append(
            f"reprojection error {est.rms_px:.3f} px > {args.max_reprojection_px:g} px: the "
            "target moved, is bent or is another size than --squares/--square-mm say"
        )
    if np.linalg.norm(dt) > args.max_offset_mm or deg > args.max_offset_deg:
        refuse.append(
            f"{np.linalg.norm(dt):.1f} mm and {deg:.1f} deg from the nominal pose (limits "
            f"{args.max_offset_mm:g} mm, {args.max_offset_deg:g} deg): is the target where "
            "--placement / --board-*-mm say, the right way up, its squares --square-mm?"
        )
    if refuse:
        for r in refuse:
            print(f"beltgrip calibrate camera: refused: {r}", file=sys.stderr)
        return 1
    if path is None:
        print("dry run: nothing written")
        return 0
    cam = store.CameraCalibration(
        made=store.now_iso(),
        serial=serial,
        T_hand_camera=est.as_list(),
        reprojection_px=round(est.rms_px, 4),
        views=est.views,
        target=f"{board.describe()}; {placement.describe()}",
    )
    try:
        store.update_calibration(path, hand=choice.namespace, camera=cam)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot write the calibration: {exc}") from None
    print(
        f"wrote [camera] of {path} (camera {serial or 'serial unknown: pass --serial'}); the "
        "capture node uses it from its next start"
    )
    return 0

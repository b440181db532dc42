"""Replay recordings through today's perception and controller; fail on any difference.

For each FILE (a .mcap recording, or a folder: its *.mcap files) the recorded inputs
(camera.color, camera.depth, camera.info, hand.state) go through the perception and the
controller in lock-step, built with the parameters the session ran with (the pipeline
text stored in the recording), and the observations, commands and controller states they
produce are compared with the recorded ones, message by message (paired by header seq).

Tolerances: none by default. The logic is deterministic, so unchanged code reproduces
the recorded bytes; only perception.object.processing_ms (a wall-clock measurement) is
never compared. --atol admits float differences (a recording from another machine, whose
OpenCV may round differently).

In-process by default (the nodes' logic called directly, no bus). --bus runs the same
through processes and Zenoh instead: router, perception, controller and the replayer in
lock-step (`beltgrip replay --lockstep`), and compares what comes back over the bus.

After an intended change of the perception or the controller, the reference sessions go
stale: regenerate them with `python recordings/make_reference.py`.

Examples:
  beltgrip regress recordings/
  beltgrip regress run.mcap --set controller.K_b_pos=0.12     # what would this change?
  beltgrip regress run.mcap --pipeline pipelines/sim.toml --json
  beltgrip regress recordings/drop.mcap --bus

Exit status: 0 every file reproduced, 1 a regression (a difference, or a recorded output
not reproduced), 2 a file that cannot be regressed (unreadable, undecodable messages such
as a `beltgrip export` copy's, damaged without --allow-damaged, no pipeline text, no
inputs) or bad options; the other files of a folder are still regressed.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def _setting(text: str) -> tuple[str, str, Any]:
    """`controller.K_theta=0.4` -> ("controller", "K_theta", 0.4); values are JSON, else
    strings (`controller.method=A`)."""
    name, eq, value = text.partition("=")
    node, dot, fld = name.partition(".")
    if not eq or not dot or not fld:
        raise argparse.ArgumentTypeError(f"expected NODE.FIELD=VALUE, got {text!r}")
    try:
        v: Any = json.loads(value)
    except json.JSONDecodeError:
        v = value
    return node.strip(), fld.strip(), v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "files", nargs="+", metavar="FILE", help="recordings, or folders of *.mcap files"
    )
    parser.add_argument(
        "--atol",
        type=float,
        default=0.0,
        metavar="X",
        help="admit float differences up to X (default 0: exact)",
    )
    parser.add_argument(
        "--pipeline",
        metavar="FILE",
        help="take the perception and controller parameters from this pipeline file "
        "instead of the recording's",
    )
    parser.add_argument(
        "--set",
        dest="settings",
        action="append",
        default=[],
        type=_setting,
        metavar="NODE.FIELD=VALUE",
        help="change one perception or controller parameter (repeatable), e.g. "
        "controller.K_b_pos=0.12",
    )
    parser.add_argument(
        "--bus",
        action="store_true",
        help="replay over Zenoh through the node processes instead of in-process",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=120.0,
        metavar="S",
        help="--bus: give up when no answer came for S seconds (default 120)",
    )
    parser.add_argument(
        "--allow-damaged",
        action="store_true",
        help="compare the readable part of a damaged file (up to its first damage)",
    )
    parser.add_argument("--json", action="store_true", help="print JSON reports")


def main(args: argparse.Namespace) -> int:
    from beltgrip.recording.reader import RecordingError
    from beltgrip.recording.regress import RegressError, recording_files, regress_file
    from beltgrip.recording.regress_compare import Tolerances
    from beltgrip.schemas.codec import MessageError

    try:
        tol = Tolerances(atol=args.atol)
        files = recording_files(args.files)
    except (ValueError, RegressError) as exc:
        print(f"beltgrip regress: {exc}", file=sys.stderr)
        return 2
    overrides: dict[str, dict[str, Any]] = {}
    for node, fld, value in args.settings:
        overrides.setdefault(node, {})[fld] = value
    worst = 0
    reports = []
    for path in files:
        try:
            if args.bus:
                from beltgrip.recording.regress_bus import regress_over_bus

                rep = regress_over_bus(
                    path, tol, args.pipeline, overrides, args.allow_damaged, args.timeout
                )
            else:
                rep = regress_file(path, tol, args.pipeline, overrides, args.allow_damaged)
        except (RecordingError, RegressError) as exc:
            print(f"beltgrip regress: {exc}", file=sys.stderr)
            worst = 2
            continue
        except MessageError as exc:  # not ours to decode (an export, another version)
            print(f"beltgrip regress: {exc} (not a beltgrip recording?)", file=sys.stderr)
            worst = 2
            continue
        reports.append(rep.to_dict())
        if not args.json:
            print(rep.text(), flush=True)
        if rep.regressed and worst < 2:
            worst = 1
    if args.json:
        print(json.dumps(reports, indent=2))
    if not args.json and len(files) > 1:
        bad = sum(r["regressed"] for r in reports)
        print(f"{len(files)} files: {bad} regressed, {len(files) - len(reports)} not usable")
    return worst

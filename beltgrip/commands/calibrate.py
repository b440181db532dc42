"""Calibrate this hand: the fingers' zero and stroke, the camera's pose, an object's colours.

Each part writes its own section of the pipeline's calibration file (the pipeline's
`calibration` setting, e.g. ~/.config/beltgrip/hand0.toml; --file overrides it), which
the motor bridge, the controller, capture and perception read at start
(beltgrip/calibration/store.py). Run them in this order on a new hand:

  beltgrip calibrate fingers --pipeline pipelines/robot.toml   # motors only, bridge stopped
  beltgrip calibrate camera --pipeline pipelines/robot.toml    # a target at a known place
  beltgrip calibrate colour --pipeline pipelines/robot.toml --object square

`beltgrip calibrate PART --help` says what each needs.
Exit status: 0 when the part was measured and written; 1 when the measurement failed (the
reason is printed); 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from beltgrip.hand import ConfigError

# part -> the module that measures it (each has add_arguments(parser) and main(args))
PARTS = {
    "fingers": "beltgrip.commands._calibrate_fingers",
    "camera": "beltgrip.commands._calibrate_camera",
    "colour": "beltgrip.commands._calibrate_colour",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="part", required=True, metavar="PART")
    for name, module_name in PARTS.items():
        module = importlib.import_module(module_name)
        doc = (module.__doc__ or "").strip()
        p = sub.add_parser(
            name,
            help=doc.splitlines()[0] if doc else "",
            description=doc,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)


def main(args: argparse.Namespace) -> int:
    try:
        return int(importlib.import_module(PARTS[args.part]).main(args) or 0)
    except ConfigError as exc:
        print(f"beltgrip calibrate {args.part}: {exc}", file=sys.stderr)
        return 2

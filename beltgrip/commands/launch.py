"""Start every node of a pipeline file as its own process and supervise them.

Logs of each node are prefixed with its name. A node that exits is reported (never
restarted silently); Ctrl-C stops all nodes, sources first and the recorder and router
last, so recordings are closed properly. Exit status: 0 when every node stopped cleanly,
1 when one failed, 2 for a bad pipeline file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from beltgrip.hand import ConfigError
from beltgrip.launch import Launcher
from beltgrip.pipeline import load_pipeline


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("pipeline", help="pipeline file (a path, or a name in pipelines/)")
    parser.add_argument(
        "--only",
        metavar="GROUP",
        choices=["robot", "workstation"],
        help="start only the nodes of this host group",
    )
    parser.add_argument("--check", action="store_true", help="validate the file and exit")


def main(args: argparse.Namespace) -> int:
    try:
        pipeline = load_pipeline(args.pipeline)
        pipeline.hand()
    except ConfigError as exc:
        print(f"beltgrip launch: {exc}", file=sys.stderr)
        return 2
    if args.check:
        for name in pipeline.names(args.only):
            spec = pipeline.spec.nodes[name]
            print(f"{name}: {spec.type} ({spec.group})")
        return 0
    try:
        return Launcher(pipeline, Path(pipeline.path), group=args.only).run()
    except RuntimeError as exc:
        print(f"beltgrip launch: {exc}", file=sys.stderr)
        return 1

"""Publish a recording back onto the bus, for the pipeline to process offline.

Modes: at the recorded pace times --rate (default), --fast (as fast as the bus takes),
or --lockstep (after each trigger message, a colour frame by default, wait until the
pipeline has answered its seq on the answer topic, control.command by default).

What is published: by default the recorded inputs of a pipeline (camera.color,
camera.depth, camera.info, hand.state), since a replay feeds a live pipeline that computes
the rest; publishing the recorded outputs as well doubled every perception and control
topic there, and the live nodes counted the interleaved seqs as losses. --topic selects
other topics, --all every recorded one (for a bus with no pipeline: a viewer, a
recorder). Recorded node heartbeats are left out unless --topic selects them. The first
line says which topics are published and which are left out.

Keys on a terminal: space pause/resume, s one message while paused, q quit.

Examples:
  beltgrip replay run.mcap --connect tcp/127.0.0.1:7447          # the inputs
  beltgrip replay run.mcap --connect tcp/127.0.0.1:7447 --all    # every recorded topic
  beltgrip replay run.mcap --pipeline pipelines/sim.toml --lockstep \
      --topic 'camera.*' --topic hand.state
  beltgrip replay run.mcap --connect tcp/127.0.0.1:7447 --rate 0.5 --start-offset 3 \
      --duration 5 --loop --remap hand1

Its status is published as node `replay-<host>-<pid>` (or `--name`): a pipeline's replayer
is node `replayer`, and two publishers on one status key make both unreadable (as for
`beltgrip record`).

Exit status: 0 done, 2 unreadable or damaged file (use `beltgrip recover`) or bad options.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from beltgrip.commands._args import process_node_name
from beltgrip.hand import ConfigError
from beltgrip.recording.cli_common import add_bus_arguments, bus_from_args

# What a pipeline consumes; its nodes compute the rest (beltgrip.recording.regress.INPUTS,
# which is not imported here: it loads perception and the controller for a --help).
INPUTS = ("camera.color", "camera.depth", "camera.info", "hand.state")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="recording to replay")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--fast", action="store_true", help="as fast as possible")
    mode.add_argument(
        "--lockstep",
        action="store_true",
        help="wait for the pipeline's answer to each trigger message",
    )
    parser.add_argument("--rate", type=float, default=1.0, help="pace multiplier (default 1)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        "--topic",
        "--topics",
        dest="include",
        action="append",
        default=[],
        metavar="GLOB",
        help="replay only matching topics/keys (repeatable; default: the recorded inputs, "
        + ", ".join(INPUTS)
        + ")",
    )
    which.add_argument(
        "--all",
        action="store_true",
        help="replay every recorded topic, outputs included (onto a bus with no pipeline)",
    )
    parser.add_argument(
        "--exclude",
        action="append",
        default=None,
        metavar="GLOB",
        help="do not replay matching topics (default: node.status)",
    )
    parser.add_argument(
        "--start-offset", type=float, default=0.0, metavar="S", help="skip the first S seconds"
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=0.0,
        metavar="S",
        help="replay only S seconds (0: to the end)",
    )
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.add_argument(
        "--remap",
        default="",
        metavar="NAMESPACE",
        help="publish into this namespace instead of the recorded one",
    )
    parser.add_argument("--trigger", default="camera.color", help="lock-step trigger topic")
    parser.add_argument("--answer", default="control.command", help="lock-step answer topic")
    parser.add_argument("--answer-timeout", type=float, default=2.0, metavar="S")
    parser.add_argument(
        "--allow-damaged", action="store_true", help="replay the readable part of a damaged file"
    )
    parser.add_argument(
        "--name",
        default=None,
        help="node name for the status key (default: replay-<host>-<pid>)",
    )
    add_bus_arguments(parser)


def main(args: argparse.Namespace) -> int:
    from beltgrip.bus.runtime import run_node
    from beltgrip.nodes import replayer
    from beltgrip.recording.reader import RecordingError, open_recording
    from beltgrip.recording.replay import ReplayError, ReplayOptions

    mode = "fast" if args.fast else "lockstep" if args.lockstep else "pace"
    # check the file and the options before touching the bus: with no router there, a
    # bad value would otherwise show as a connect timeout, not as what is wrong
    exclude = ["node.status"] if args.exclude is None else args.exclude
    try:
        with open_recording(args.file, allow_damaged=args.allow_damaged) as f:
            recorded = replayer.recorded_topics(f)
            include = list(args.include)
            if not include and not args.all:
                include = [t for t in INPUTS if t in recorded]
            published = replayer.select(f, include, exclude)
        ReplayOptions(
            mode=mode,
            rate=args.rate,
            start_offset_s=args.start_offset,
            duration_s=args.duration,
            trigger=args.trigger,
            answer=args.answer,
        )
    except (RecordingError, ReplayError, KeyError) as exc:
        msg = str(exc).strip('"')  # a KeyError's text comes quoted
        print(f"beltgrip replay: {msg}", file=sys.stderr)
        return 2
    if not published:
        what = (
            f"--topic {' '.join(args.include)}"
            if args.include
            else "--all"
            if args.all
            else f"the inputs {', '.join(INPUTS)}"
        )
        print(
            f"beltgrip replay: {args.file}: no recorded topic matches {what} "
            f"(recorded: {', '.join(recorded)}); choose with --topic, or --all",
            file=sys.stderr,
        )
        return 2
    print(f"beltgrip replay: {describe(recorded, published, args)}", flush=True)
    try:
        choice = bus_from_args(args)
        name = process_node_name("replay", args.name)
    except ConfigError as exc:
        print(f"beltgrip replay: {exc}", file=sys.stderr)
        return 2
    params = replayer.Params(
        file=str(Path(args.file).absolute()),
        mode=mode,
        rate=args.rate,
        include=include,
        exclude=exclude,
        start_offset_s=args.start_offset,
        duration_s=args.duration,
        loop=args.loop,
        remap=args.remap,
        trigger=args.trigger,
        answer=args.answer,
        answer_timeout_s=args.answer_timeout,
        allow_damaged=args.allow_damaged,
    )
    return run_node(
        name,
        "replayer",
        replayer.run,
        params,
        choice.bus,
        choice.namespace,
        choice.hand,
        choice.pipeline_dir,
    )


def describe(recorded: list[str], published: list[str], args: argparse.Namespace) -> str:
    """The line that says what goes onto the bus and what does not, and why: a live
    pipeline that also receives recorded outputs shows doubled topics and losses, with
    nothing on the screen saying where they came from."""
    left = [t for t in recorded if t not in published]
    why = (
        "every recorded topic (--all)"
        if args.all
        else "the selected topics (--topic)"
        if args.include
        else "the recorded inputs; the live pipeline computes the rest (--all replays them too)"
    )
    line = f"publishing {', '.join(published)}: {why}"
    return line + (f"; not published: {', '.join(left)}" if left else "")

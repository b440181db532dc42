"""Record every topic of a namespace (or a filtered set) to an MCAP file.

Each key gets its own channel (msgpack messages, JSON Schema from schemas/), log time is
the receive time, publish time and sequence come from each message's header. Chunks are
closed every --chunk-duration seconds at the latest, so a killed recorder loses at most
that much; `beltgrip recover` makes a crashed file indexed again. Per-topic received,
written and seq-gap counts are logged while recording, printed on exit (Ctrl-C) and stored
in the file's `beltgrip.stop` metadata.

Its status is published as node `record-<host>-<pid>` (or `--name`), on a key of its own:
a pipeline's recorder is node `recorder`, and two publishers on one status key make both
unreadable (interleaved seqs, counters of one process overwriting the other's), and a
lock-step simulator waiting for its pipeline's `recorder` would take this one's
`subscribed` for it.

Examples:
  beltgrip record -o run.mcap --connect tcp/127.0.0.1:7447
  beltgrip record -o run.mcap --pipeline pipelines/sim.toml --exclude 'camera.depth'
  beltgrip record -o run.mcap --connect tcp/127.0.0.1:7447 --split-size-mb 2000
"""

from __future__ import annotations

import argparse
import sys

from beltgrip.commands._args import process_node_name
from beltgrip.hand import ConfigError
from beltgrip.recording.cli_common import add_bus_arguments, bus_from_args
from beltgrip.recording.cpu_share import check_share
from beltgrip.recording.recorder import DEFAULT_CPU_SHARE


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-o",
        "--output",
        default="session-{time}.mcap",
        help="output file; {time} becomes the start time (default: session-{time}.mcap)",
    )
    parser.add_argument(
        "--include",
        action="append",
        default=[],
        metavar="GLOB",
        help="record only topics/keys matching (repeatable; default all)",
    )
    parser.add_argument(
        "--exclude",
        action="append",
        default=[],
        metavar="GLOB",
        help="do not record topics/keys matching (repeatable)",
    )
    parser.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd")
    parser.add_argument(
        "--compression-level",
        type=int,
        default=1,
        help="zstd/lz4 level (1: fast enough for 90 fps colour + depth)",
    )
    parser.add_argument(
        "--cpu-share",
        type=float,
        default=DEFAULT_CPU_SHARE,
        metavar="CORES",
        help="the most of one core the recorder may spend (default %(default)s); over it, "
        "chunks are stored uncompressed and `beltgrip compress` shrinks the file afterwards",
    )
    parser.add_argument("--chunk-size-mb", type=float, default=4.0)
    parser.add_argument(
        "--chunk-duration",
        type=float,
        default=0.5,
        metavar="S",
        help="close a chunk after this many seconds (bounds crash loss)",
    )
    parser.add_argument(
        "--split-size-mb",
        type=float,
        default=0.0,
        help="start a new file after this many MB (0: never)",
    )
    parser.add_argument(
        "--split-duration",
        type=float,
        default=0.0,
        metavar="S",
        help="start a new file after this many seconds (0: never)",
    )
    parser.add_argument(
        "--queue-mb",
        type=float,
        default=256.0,
        help="memory for received-but-unwritten data; when full, messages are dropped and"
        " counted (the recorder never holds the publishers back)",
    )
    parser.add_argument(
        "--fsync",
        action="store_true",
        help="fsync every chunk (survives a power cut, not only a crash)",
    )
    parser.add_argument(
        "--name",
        default=None,
        help="node name for the status key (default: record-<host>-<pid>)",
    )
    add_bus_arguments(parser)


def main(args: argparse.Namespace) -> int:
    from beltgrip.bus.runtime import run_node
    from beltgrip.nodes import recorder

    try:
        check_share(args.cpu_share)
    except ValueError as exc:
        print(f"beltgrip record: --cpu-share: {exc}", file=sys.stderr)
        return 2
    try:
        choice = bus_from_args(args)
        params = recorder.Params(
            output=args.output,
            include=args.include,
            exclude=args.exclude,
            compression=args.compression,
            compression_level=args.compression_level,
            cpu_share=args.cpu_share,
            chunk_size_mb=args.chunk_size_mb,
            chunk_duration_s=args.chunk_duration,
            split_size_mb=args.split_size_mb,
            split_duration_s=args.split_duration,
            queue_mb=args.queue_mb,
            fsync=args.fsync,
            pipeline_file=str(choice.pipeline_file or ""),
        )
    except ConfigError as exc:
        print(f"beltgrip record: {exc}", file=sys.stderr)
        return 2
    import pathlib

    # `-o` is relative to the current folder, not to the pipeline's
    params.output = str(pathlib.Path(params.output).absolute())
    try:
        name = process_node_name("record", args.name)
    except ConfigError as exc:
        print(f"beltgrip record: {exc}", file=sys.stderr)
        return 2
    return run_node(
        name,
        "recorder",
        recorder.run,
        params,
        choice.bus,
        choice.namespace,
        choice.hand,
        choice.pipeline_dir,
        pipeline_path=choice.pipeline_file,
        hand_path=choice.hand_file,
    )

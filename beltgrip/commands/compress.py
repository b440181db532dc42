"""Compress finished recordings: the same messages, in a smaller file.

Live, the recorder compresses only what its share of a core allows (`--cpu-share`, 30 %)
and stores the other chunks as they are: at 90 fps colour + depth on two cores, most of
them. Run this once the session is over. Each IN is rewritten with zstd (level --level,
the level's own match table): the same messages (bytes, times, sequences), the channels
and schemas they are on, and the metadata in its place, plus a `beltgrip.compress`
record. Without -o, each IN is replaced, and only once its copy is on the disk and has
been read back whole; with -o (one IN), IN is kept. A file with no chunk stored
uncompressed is left as it is (--force recompresses it), as is one with no message. A
damaged file is refused: `beltgrip recover IN OUT` keeps what is readable, compressed.

Examples:
  beltgrip compress runs/session-*.mcap
  beltgrip compress run.mcap -o run-small.mcap --level 9

Exit status: 0 every IN written or left as it is, 1 an IN unreadable or damaged, or a
copy that could not be written (the others are still done), 2 for bad arguments (an IN
that does not exist, -o with several INs or OUT = IN, a bad --level).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from beltgrip.commands._args import inputs_exist
from beltgrip.recording.mcap_writer import WriterError
from beltgrip.recording.reader import RecordingError
from beltgrip.recording.tools import COMPRESS_LEVEL, compress


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", metavar="IN", nargs="+", help="recordings to compress")
    parser.add_argument(
        "-o", "--output", metavar="OUT", help="write here and keep IN (one IN only)"
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="recompress a file that has no chunk stored uncompressed",
    )
    parser.add_argument(
        "--level",
        type=int,
        default=COMPRESS_LEVEL,
        help=f"zstd level, 1-22 (default {COMPRESS_LEVEL})",
    )


def main(args: argparse.Namespace) -> int:
    if args.output and len(args.inputs) > 1:
        print("beltgrip compress: -o takes one IN; without -o each IN is replaced", file=sys.stderr)
        return 2
    if not 1 <= args.level <= 22:
        print(f"beltgrip compress: --level must be 1-22, got {args.level}", file=sys.stderr)
        return 2
    if not inputs_exist("compress", args.inputs):
        return 2
    if args.output and Path(args.output).resolve() == Path(args.inputs[0]).resolve():
        print("beltgrip compress: OUT is IN; leave out -o to compress in place", file=sys.stderr)
        return 2
    failed = 0
    for path in args.inputs:
        try:
            rep = compress(path, args.output, args.level, args.force, show_progress=True)
            print(rep.text(), flush=True)
        except (RecordingError, WriterError, OSError) as exc:
            print(f"beltgrip compress: {exc}", file=sys.stderr)
            failed += 1
    return 1 if failed else 0

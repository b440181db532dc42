"""Make a valid, indexed MCAP file from a truncated or partly corrupted one.

Streams IN from the start and keeps every complete chunk whose CRC checks (a chunk is at
most --chunk-duration of the recorder, 0.5 s by default); a corrupted chunk is skipped and
reading resumes at the next good one. Writes OUT with the source's channels, schemas and
metadata plus a `beltgrip.recover` record, and prints what was lost.

Exit status: 0 when OUT was written (even if data was lost: the report says what), 1 when
nothing in IN is readable (empty, not MCAP, no complete chunk), 2 for bad arguments (an
IN that does not exist).
"""

from __future__ import annotations

import argparse
import sys

from beltgrip.commands._args import inputs_exist
from beltgrip.recording.mcap_writer import WriterError, WriterOptions
from beltgrip.recording.reader import RecordingError
from beltgrip.recording.tools import recover


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN", help="damaged recording")
    parser.add_argument("output", metavar="OUT", help="recovered recording to write")
    parser.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd")


def main(args: argparse.Namespace) -> int:
    if not inputs_exist("recover", [args.input]):
        return 2
    try:
        rep = recover(args.input, args.output, WriterOptions(compression=args.compression))
    except (RecordingError, WriterError) as exc:
        print(f"beltgrip recover: {exc}", file=sys.stderr)
        return 1
    print(rep.text())
    return 0

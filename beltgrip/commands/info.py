"""Show what a recording holds: topics, types, counts, rates, duration, gaps, losses.

Reads every message: counts, rates and seq gaps are measured from the messages themselves,
so every chunk is decoded. An intact file is read through its index (channels, metadata
and the chunk list from the summary, no record walk); a truncated or damaged one through
the tolerant pass, which reads what is left. The report is the same either way. The
recorder's own received/written counts come from the file's metadata. Damage (truncation,
unreadable chunks) is listed with byte offsets.

A loss is a message published and never received (a seq gap, shown with the time it
spans) or received and not written. Seqs a node skipped on purpose (perception's
keep-latest: its observations and the controller's answers carry the frames' seqs) are
shown apart, with the nodes' own `superseded:` counts from their recorded status, and
are not losses; nor is a reset or forged seq (a "seq jump"). See
beltgrip/recording/accounting.py.

Exit status: 0 for a complete file with no losses, 1 when the file is unreadable (empty,
not MCAP), 2 for bad arguments (a FILE that does not exist; nothing is read then), 3 when
it is damaged or records losses (what is readable is still shown).
"""

from __future__ import annotations

import argparse
import json
import sys

from beltgrip.commands._args import inputs_exist
from beltgrip.recording.reader import RecordingError
from beltgrip.recording.tools import info


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="MCAP recording(s)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def main(args: argparse.Namespace) -> int:
    if not inputs_exist("info", args.files):
        return 2
    worst = 0
    for path in args.files:
        try:
            rep = info(path)
        except RecordingError as exc:
            print(f"beltgrip info: {exc}", file=sys.stderr)
            worst = max(worst, 1) if worst != 3 else 3
            continue
        print(json.dumps(rep.to_dict(), indent=2) if args.json else rep.text())
        if rep.damaged or rep.losses:
            worst = 3
    return worst

"""Export a recording for viewers: Foxglove-readable MCAP, or the camera as H.264 mp4 video.

--format foxglove: a copy with JSON message encoding (Foxglove does not decode msgpack);
  images (camera colour, depth as a colour map, perception overlay) become
  foxglove.CompressedImage JPEGs, so the Image panel shows them; and the live view's
  channels (hand0/view/...: the Fig. 8 annotations, the signals, the hand as a scene), made
  by the live node's own conversion, so the layout docs/foxglove-layout.json shows a
  recording as it shows a running pipeline (docs/live-view.md; --no-view leaves them out).
--format mp4: the recorded overlay (perception.overlay) as H.264 video (browsers play it), or,
  when the recording has none, the colour camera with the recorded observation drawn by
  the same overlay drawer (Fig. 8, caption, legend); frame rate from the stamps unless --fps.

Exit status: 0 written, 1 unreadable input or nothing to export, 2 for bad arguments
(an IN that does not exist).
"""

from __future__ import annotations

import argparse
import sys

from beltgrip.commands._args import inputs_exist
from beltgrip.recording.mcap_writer import WriterError
from beltgrip.recording.reader import RecordingError, TopicFilter
from beltgrip.recording.tools import export_foxglove, export_mp4


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN", help="recording")
    parser.add_argument("output", metavar="OUT", help="file to write (.mcap or .mp4)")
    parser.add_argument("--format", choices=["foxglove", "mp4"], required=True)
    parser.add_argument(
        "--include",
        action="append",
        default=[],
        metavar="GLOB",
        help="foxglove: export only matching topics (repeatable)",
    )
    parser.add_argument(
        "--exclude",
        action="append",
        default=[],
        metavar="GLOB",
        help="foxglove: skip matching topics (repeatable)",
    )
    parser.add_argument(
        "--no-view",
        action="store_true",
        help="foxglove: without the live view's channels (annotations, signals, scene)",
    )
    parser.add_argument("--jpeg-quality", type=int, default=90)
    parser.add_argument("--fps", type=float, default=None, help="mp4 frame rate")


def main(args: argparse.Namespace) -> int:
    if not inputs_exist("export", [args.input]):
        return 2
    try:
        if args.format == "foxglove":
            counts = export_foxglove(
                args.input,
                args.output,
                TopicFilter(args.include, args.exclude),
                jpeg_quality=args.jpeg_quality,
                view=not args.no_view,
            )
            for k, n in sorted(counts.items()):
                print(f"{k:<32} {n:>8}")
            print(f"wrote {args.output}")
        else:
            n = export_mp4(args.input, args.output, fps=args.fps)
            print(f"wrote {n} frames to {args.output}")
    except (RecordingError, WriterError) as exc:
        print(f"beltgrip export: {exc}", file=sys.stderr)
        return 1
    return 0

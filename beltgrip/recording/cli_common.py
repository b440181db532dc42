"""Bus options shared by `beltgrip record` and `beltgrip replay`."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from beltgrip.bus.runtime import BusConfig
from beltgrip.hand import DEFAULT_HAND_FILE, HandConfig, load_hand
from beltgrip.schemas import topics


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("bus")
    g.add_argument(
        "--pipeline",
        metavar="FILE",
        help="take the bus, namespace and hand from this pipeline file",
    )
    g.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--mode", choices=["client", "peer"], default="client", help="Zenoh mode (client)"
    )
    g.add_argument(
        "--namespace",
        default=None,
        help=f"topic namespace (default: the pipeline's, else {topics.DEFAULT_NAMESPACE})",
    )


@dataclass
class BusChoice:
    bus: BusConfig
    namespace: str
    hand: HandConfig | None
    pipeline_dir: Path
    pipeline_file: Path | None
    hand_file: Path  # the file `hand` was read from (the recorder's provenance)


def bus_from_args(args: argparse.Namespace) -> BusChoice:
    """Raises beltgrip.hand.ConfigError for a bad pipeline file."""
    if args.pipeline:
        from beltgrip.pipeline import load_pipeline

        p = load_pipeline(args.pipeline)
        bus = p.bus(tuple(args.connect))
        ns = args.namespace if args.namespace is not None else p.spec.namespace
        return BusChoice(bus, ns, p.hand(), p.dir, p.path, p.hand_path())
    bus = BusConfig(
        mode=args.mode,
        connect=tuple(args.connect),
        zenoh_config={"connect/timeout_ms": 10000} if args.mode == "client" else {},
    )
    ns = args.namespace if args.namespace is not None else topics.DEFAULT_NAMESPACE
    return BusChoice(bus, ns, load_hand(), Path.cwd(), None, DEFAULT_HAND_FILE)

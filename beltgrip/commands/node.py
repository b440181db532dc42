"""Run one node of a pipeline file in this process (what `launch` starts for each node).

Exit status: the node's own (0 on a clean stop), 2 for a bad pipeline file or name.
"""

from __future__ import annotations

import argparse
import sys

from beltgrip.bus.runtime import run_node
from beltgrip.hand import ConfigError
from beltgrip.pipeline import load_pipeline, node_module


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", help="the node's name in the pipeline file")
    parser.add_argument("--pipeline", required=True, help="pipeline file")


def main(args: argparse.Namespace) -> int:
    try:
        pipeline = load_pipeline(args.pipeline)
        if args.name not in pipeline.spec.nodes:
            known = ", ".join(pipeline.spec.nodes)
            raise ConfigError(f"{pipeline.path}: no node {args.name!r} (nodes: {known})")
        hand = pipeline.hand()
        spec = pipeline.spec.nodes[args.name]
        module = node_module(spec.type)
        bus = pipeline.bus_for(args.name)
    except ConfigError as exc:
        print(f"beltgrip node: {exc}", file=sys.stderr)
        return 2
    return run_node(
        args.name,
        spec.type,
        module.run,
        pipeline.params[args.name],
        bus,
        pipeline.spec.namespace,
        hand,
        pipeline.dir,
        pipeline_path=pipeline.path,
        hand_path=pipeline.hand_path(),
        pipeline_nodes={n: node.type for n, node in pipeline.spec.nodes.items()},
        background=getattr(module, "BACKGROUND", False),
        calibration_path=pipeline.calibration_path(),
    )

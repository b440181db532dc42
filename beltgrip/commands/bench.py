"""Measure how fast the pipeline is (JSON on stdout, a readable table on stderr).

Sections: perception, controller, end to end over Zenoh with the recorder on, the same
three hops in raw Zenoh alone, recorder, raw disk, simulator, evaluation trials per
minute, motor bridge, capture, closed loop;
and, named with --only, the same graph on dora-rs (where dora-rs is installed; with the
recorder and without, beside ours) and the hardware-in-the-loop pipeline as shipped, ten
runs of the square.

Runs each area's benchmark (beltgrip/bench/<area>.py) in turn as a child process, in the
same run as its baseline: plain full-frame OpenCV beside perception, the nodes' logic
in-process and the raw Zenoh hops beside the bus, the raw disk beside the recorder, the
wire time beside the motor bridge. Medians and p99 over many repetitions; the load
average before and after says how busy the machine was. The default scale runs in under
5 minutes on 2 cores.

Examples:
  beltgrip bench > figures.json             # everything; the table on the terminal
  beltgrip bench --only perception,e2e      # some sections
  beltgrip bench --scale 0.05 --no-table    # a quick smoke run
  beltgrip bench --only e2e,dora --budget-s 600   # our bus beside dora-rs (~5 min)
  beltgrip bench --only hil --budget-s 600        # hardware in the loop, 10 runs (~3 min)

Exit status: 0 when every section ran, 1 if one failed (its error is in the JSON),
2 for bad arguments.
"""

from __future__ import annotations

import argparse

from beltgrip.bench import suite


def add_arguments(parser: argparse.ArgumentParser) -> None:
    suite.add_arguments(parser)


def main(args: argparse.Namespace) -> int:
    return suite.run_from_args(args)

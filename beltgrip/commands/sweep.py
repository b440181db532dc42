"""Run the evaluation's grid once per value of a parameter: a sensitivity study in one command.

    beltgrip sweep --set nodes.sim.params.sim.friction_scale=1.0,1.222,1.5 --quick --jobs 2
    beltgrip sweep --set hand.belt_rubber.friction_on_pla=0.9,1.1 --objects rectangle
    beltgrip sweep --set nodes.sim.params.sim.belt_segments=12,24,36 --ray local

`--set PATH=V1,V2,...` names a parameter of the pipeline file by its path in it, or of the
hand file with the prefix `hand.`; give --set again to sweep several (every combination).
The grid options are eval's (methods, objects, sizes, trials, goal, seed, --jobs or
--ray). Writes into --out: one folder per point (`PATH=VALUE`, each a complete eval run
with the pipeline and hand files it ran with), sweep.json and sweep.md (the rates side by
side) and sweep.png (success and dropping against the first parameter). Resumable: rerun
with the same --out to finish an interrupted sweep.

Exit status: 0 when every trial of every point ran, 1 if a trial errored (listed in its
point's tables), 2 for bad arguments (a --set that names nothing, a bad value, named).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from beltgrip.commands._args import writable_out
from beltgrip.commands.eval import GridError, add_grid_arguments, grid_specs
from beltgrip.eval.cluster import ClusterError
from beltgrip.eval.experiment import SettingsError, run_grid
from beltgrip.eval.report import split_errors, write_reports
from beltgrip.eval.sweep import (
    SweepError,
    folder_name,
    parse_setting,
    plot,
    points,
    summary_row,
    table_md,
    write_point,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        dest="settings",
        action="append",
        required=True,
        metavar="PATH=V1,V2",
        help="a parameter and its values: a pipeline path (nodes.sim.params.sim.X) or "
        "hand.SECTION.KEY; repeat for several",
    )
    add_grid_arguments(parser)
    parser.add_argument("--out", default="", help="output folder (default runs/sweep-TIME)")


def main(args: argparse.Namespace) -> int:
    try:
        pts = points([parse_setting(s) for s in args.settings])
    except SweepError as exc:
        print(f"beltgrip sweep: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out or f"runs/sweep-{time.strftime('%Y%m%d-%H%M%S')}")
    if not writable_out("sweep", out):
        return 2
    try:  # every point's files first: a bad path or value stops before any trial runs
        files = [write_point(args.pipeline, pt, out / folder_name(pt)) for pt in pts]
        specs = [grid_specs(args, str(f)) for f in files]
    except (SweepError, GridError) as exc:
        print(f"beltgrip sweep: {exc}", file=sys.stderr)
        return 2
    print(f"beltgrip sweep: {len(pts)} points x {len(specs[0])} trials -> {out}", file=sys.stderr)
    rows, errored = [], 0
    for pt, pipeline_file, point_specs in zip(pts, files, specs, strict=True):
        folder = out / folder_name(pt)
        print(f"beltgrip sweep: {folder_name(pt)}", file=sys.stderr)
        t0 = time.monotonic()
        try:
            records = run_grid(
                point_specs, folder, str(pipeline_file), args.jobs, args.goal_deg,
                False, args.seed, args.ray,
            )  # fmt: skip
        except (SettingsError, ClusterError) as exc:
            print(f"beltgrip sweep: {folder_name(pt)}: {exc}", file=sys.stderr)
            return 2
        meta = {"wall_s": round(time.monotonic() - t0, 1), "jobs": args.jobs, "ray": args.ray}
        write_reports(records, folder, {**meta, "seed": args.seed, "point": pt})
        errored += len(split_errors(records)[1])
        rows.append(summary_row(pt, records))
    doc = {"settings": args.settings, "points": rows}
    (out / "sweep.json").write_text(json.dumps(doc, indent=1))
    (out / "sweep.md").write_text(table_md(rows, args.methods))
    plot(rows, args.methods, out / "sweep.png")
    print((out / "sweep.md").read_text())
    print(f"beltgrip sweep: results in {out}/ (sweep.md, sweep.json, sweep.png, a folder a point)")
    if errored:
        print(f"beltgrip sweep: {errored} trial(s) errored: see the tables", file=sys.stderr)
    return 1 if errored else 0

"""Run the paper's experiment in simulation: methods x objects x sizes x trials.

Defaults are the paper's: the three methods, all 16 shapes, both sizes, 10 trials per
sample and method (960 trials). Trials differ by seed (start angle +-3 deg, position
+-0.5 mm, friction +-10 %, image noise); every method meets the same seeds. Runs the
nodes' logic in-process by default, in `--jobs` local processes or as tasks of a Ray
cluster (`--ray ADDRESS`: beltgrip/eval/cluster.py; `--bus`: each trial through the
Zenoh processes).
Resumable: rerun with the same --out to finish an interrupted run. The run's settings
(goal, seed, pipeline parameters, shapes) go into --out/settings.json; a rerun into a
folder whose trials were run with other settings is refused (exit 2), never mixed.

Writes into --out: settings.json, trials.jsonl (one line per trial, as they finish),
results.json, table5.md and table6.md beside the paper's figures, rates.png and angles.png.
A trial that errored (it raised instead of ending: a pipeline that failed) is no result:
it is in no table, rate or plot, but listed apart with its message (in the tables, in
results.json's summary and on stderr), and a rerun into the same --out runs it again.
--shapes-file F runs F's outlines as drawn (size "custom"; --sizes does not apply).
Exit status: 0 when every trial ran (whatever the outcomes), 1 if a trial errored,
2 for bad arguments (an unknown method or object, a bad shapes file, an --out that
cannot be written, named).

`--compare A B` runs nothing: it compares two earlier --out folders on the trials they
share (after a change of the simulator, perception or controller: what it changed), and
prints how many end the same, the rates side by side and each trial that differs.
Exit status 0, or 2 if a folder holds no results.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from beltgrip.commands._args import check_goal_deg, positive_int, writable_out
from beltgrip.eval.cluster import ClusterError
from beltgrip.eval.experiment import SettingsError, grid, run_grid
from beltgrip.eval.paper import METHODS
from beltgrip.eval.report import compare, compare_md, load_records, split_errors, write_reports
from beltgrip.eval.trial import TrialSpec, record_key
from beltgrip.hand import ConfigError
from beltgrip.pipeline import load_pipeline
from beltgrip.sim.objects import SAMPLE_NAMES, ObjectError, load_custom

SHOWN_ERRORS = 10  # errored trials printed on stderr; the tables list every one


def _list(s: str) -> list[str]:
    return [x.strip() for x in s.split(",") if x.strip()]


def add_grid_arguments(parser: argparse.ArgumentParser) -> None:
    """The grid and where it runs: eval's, and each value's grid of `beltgrip sweep`."""
    parser.add_argument(
        "--methods",
        type=_list,
        default=list(METHODS),
        help="comma-separated: proposed,A,B (default all)",
    )
    parser.add_argument(
        "--objects",
        type=_list,
        default=None,
        help="comma-separated sample names (default: all 16, or every object of --shapes-file)",
    )
    parser.add_argument(
        "--sizes",
        type=_list,
        default=["large", "small"],
        help="comma-separated: large,small (ignored with --shapes-file)",
    )
    parser.add_argument(
        "--trials", type=positive_int, default=10, help="trials per sample and method"
    )
    parser.add_argument("--quick", action="store_true", help="1 trial each")
    parser.add_argument("--jobs", type=int, default=1, help="parallel worker processes")
    parser.add_argument("--shapes-file", default="", help="custom objects (simulator JSON)")
    parser.add_argument(
        "--goal-deg", type=float, default=None, help="goal angle (default: the pipeline's, 360)"
    )
    parser.add_argument("--seed", type=int, default=0, help="base seed of the trials")
    parser.add_argument(
        "--pipeline",
        default="sim.toml",
        help="pipeline whose sim/perception/controller parameters are used",
    )
    parser.add_argument(
        "--ray",
        default="",
        metavar="ADDRESS",
        help="run the trials as tasks of a Ray cluster: ray://HOST:10001, auto, or local "
        "(starts one on this machine; --jobs does not apply); needs pip install "
        "'beltgrip[cluster]'",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_grid_arguments(parser)
    parser.add_argument(
        "--bus", action="store_true", help="run each trial through the Zenoh processes (slow)"
    )
    parser.add_argument("--out", default="", help="output folder (default runs/eval-TIME)")
    parser.add_argument(
        "--compare",
        nargs=2,
        metavar=("A", "B"),
        default=None,
        help="compare two earlier --out folders instead of running trials",
    )


def _compare(a: str, b: str) -> int:
    try:
        ra, rb = load_records(Path(a)), load_records(Path(b))
    except ValueError as exc:
        print(f"beltgrip eval --compare: {exc}", file=sys.stderr)
        return 2
    print(compare_md(compare(ra, rb), a, b), end="")
    return 0


class GridError(ValueError):
    """A grid argument that names nothing runnable; the text says which."""


def grid_specs(args: argparse.Namespace, pipeline: str | None = None) -> list[TrialSpec]:
    """The trials add_grid_arguments' options ask for, checked against `pipeline` (default
    --pipeline): an unknown method, object or size, a bad shapes file or goal is a
    GridError naming it."""
    bad = [m for m in args.methods if m not in METHODS]
    if bad:
        raise GridError(f"unknown method(s) {bad}; choose from {METHODS}")
    try:
        check_goal_deg(load_pipeline(pipeline or args.pipeline), args.goal_deg)
        if args.shapes_file:
            custom = [o.name for o in load_custom(args.shapes_file)]
            objects = args.objects or custom
            sizes = ["custom"]
            missing = [o for o in objects if o not in custom]
        else:
            objects = args.objects or list(SAMPLE_NAMES)
            sizes = args.sizes
            missing = [o for o in objects if o not in SAMPLE_NAMES]
    except (ConfigError, ObjectError) as exc:
        raise GridError(str(exc)) from None
    if missing:
        raise GridError(f"unknown object(s) {missing}")
    if any(s not in ("large", "small", "custom") for s in sizes):
        raise GridError(f"sizes are large and small, got {sizes}")
    trials = 1 if args.quick else args.trials
    return grid(args.methods, objects, sizes, trials, args.seed, args.shapes_file)


def main(args: argparse.Namespace) -> int:
    if args.compare:
        return _compare(*args.compare)
    if args.ray and args.bus:
        print("beltgrip eval: --ray runs trials in-process on the cluster; not with --bus",
              file=sys.stderr)  # fmt: skip
        return 2
    try:
        specs = grid_specs(args)
    except GridError as exc:
        print(f"beltgrip eval: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out or f"runs/eval-{time.strftime('%Y%m%d-%H%M%S')}")
    if not writable_out("eval", out):  # trials.jsonl is kept: it is what a rerun resumes
        return 2
    print(f"beltgrip eval: {len(specs)} trials -> {out}", file=sys.stderr)
    t0 = time.monotonic()
    try:
        records = run_grid(
            specs, out, args.pipeline, args.jobs, args.goal_deg, args.bus, args.seed, args.ray
        )
    except (SettingsError, ClusterError) as exc:
        print(f"beltgrip eval: {exc}", file=sys.stderr)
        return 2
    write_reports(
        records,
        out,
        {
            "wall_s": round(time.monotonic() - t0, 1),
            "jobs": args.jobs,
            "ray": args.ray,
            "seed": args.seed,
            "pipeline": args.pipeline,
        },
    )
    print((out / "table5.md").read_text())
    print(f"beltgrip eval: results in {out}/ (results.json, table5.md, table6.md, *.png)")
    errors = split_errors(records)[1]
    if errors:
        print(
            f"beltgrip eval: {len(errors)} of {len(records)} trial(s) errored (no result, in no "
            "table or rate; rerun with the same --out to run them again):",
            file=sys.stderr,
        )
        for r in errors[:SHOWN_ERRORS]:
            first = (str(r["detail"]).splitlines() or [""])[0]
            print(f"  {record_key(r)}: {first}", file=sys.stderr)
        if len(errors) > SHOWN_ERRORS:
            print(
                f"  ... and {len(errors) - SHOWN_ERRORS} more: {out}/table5.md lists them all",
                file=sys.stderr,
            )
    return 1 if errors else 0

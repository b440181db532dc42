"""Every benchmark of the project in one run: JSON on stdout, a readable table on stderr.

    python -m beltgrip.bench.suite [--scale 1.0] [--only perception,e2e,...] [--out F]

Each section runs the area's own benchmark script (beltgrip/bench/<area>.py) as a child
process, one after another (never two at once: they would measure each other), and takes
the JSON it prints. A child keeps its own settings (perception pins itself to one CPU and
OpenCV to one thread) without changing the others'. `--scale` multiplies the repetition
counts (frames, cycles, seconds); 1.0 is sized so the whole run stays under 5 minutes on a
2-core machine. A section that fails or overruns its time limit is reported with its error
and the rest still run. The optional `dora` section (the e2e graph on dora-rs, issue 20)
runs when named (`--only e2e,dora --budget-s 600`: three graphs as long as e2e's each,
past the default run's 5 minutes), and is reported as skipped, with the reason, where
dora-rs is not installed. So does the optional `hil` section (`--only hil --budget-s
600`: the hardware-in-the-loop pipeline as shipped, ten real-time runs of the square).

Shared machines are noisy: the scripts report medians and p99 over many repetitions, every
ratio is against a baseline measured in the same run (plain OpenCV beside perception, the
in-process floor beside the bus, the raw disk beside the recorder, the wire time beside the
motor bridge), and the load average before and after is in the output.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from beltgrip.bench import cpu_model
from beltgrip.bench.eval_rate import EVAL_GOAL_DEG, EVAL_OBJECTS
from beltgrip.bench.report import print_table, targets


@dataclass(frozen=True)
class Section:
    name: str
    what: str
    argv: Callable[[float], list[str]]  # the child's arguments at a scale
    timeout_s: float  # at scale 1
    # in a run without --only; False for an optional section that would not fit the
    # default run's 5 minutes (dora: three times e2e), run it with --only e2e,dora
    default: bool = True


def _n(base: float, scale: float, least: int) -> int:
    return max(least, int(round(base * scale)))


def _py(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def _warmup_arg(scale: float) -> str:
    """The bench cameras' warm-up seconds at `scale` (e2e, dora, bus_floor)."""
    return f"{max(0.5, 2.0 * min(scale, 1.0)):g}"


def _e2e_args(scale: float) -> list[str]:
    """The e2e section's sizes at `scale`; the dora section runs the same graph with the
    same ones, so the two compare frame for frame."""
    return [
        "--seconds",
        f"{max(1.0, 12.0 * scale):g}",
        "--warmup",
        _warmup_arg(scale),
        "--pool",
        str(_n(90, min(scale, 1.0), 10)),
    ]


SECTIONS: dict[str, Section] = {
    s.name: s
    for s in (
        Section(
            "perception",
            "ms per 848x480 frame, beside plain full-frame OpenCV",
            lambda k: _py("beltgrip.bench.perception", "--frames", str(_n(800, k, 20))),
            60,
        ),
        Section(
            "controller",
            "Controller.step per method (fixed counts: the script has no size option)",
            lambda k: _py("beltgrip.bench.controller"),
            60,
        ),
        Section(
            "e2e",
            "frame publication -> command at the motor side over Zenoh, recorder on",
            lambda k: _py("beltgrip.bench.e2e", *_e2e_args(k)),
            210,  # the rates' seconds twice: over the bus, then the floor paced in-process
        ),
        Section(
            "bus_floor",
            "the e2e graph's three hops alone in raw Zenoh: no codec, no work, no recorder",
            lambda k: _py(
                "beltgrip.bench.bus_floor",
                "--seconds",
                f"{max(1.0, 8.0 * k):g}",
                "--warmup",
                _warmup_arg(k),
            ),
            90,
        ),
        Section(
            "recorder",
            "colour + depth at 90 fps into the recorder",
            lambda k: _py("beltgrip.bench.recorder", "--seconds", f"{max(0.5, 5.0 * k):g}"),
            90,
        ),
        Section(
            "io",
            "raw sequential write speed where the recorder bench writes",
            lambda k: _py("beltgrip.bench.io", "--mb", f"{max(8.0, 256.0 * k):g}"),
            60,
        ),
        Section(
            "sim",
            "physics + rendering as a multiple of real time",
            lambda k: _py(
                "beltgrip.bench.sim",
                "--frames",
                str(_n(1000, k, 10)),
                "--objects",
                "circle,square,l_angle,star,pear",
            ),
            60,
        ),
        Section(
            "eval",
            f"trials per minute, --jobs 1 and 2 ({len(EVAL_OBJECTS) * 4} trials to "
            f"{EVAL_GOAL_DEG:g} deg)",
            lambda k: _py("beltgrip.bench.eval_rate", "--trials", str(_n(4, k, 1))),
            150,
        ),
        Section(
            "motor_bridge",
            "bridge cycle against the emulator (pty), beside the 4 Mbps wire time",
            lambda k: _py("beltgrip.bench.motor_bridge", "--cycles", str(_n(5000, k, 50))),
            60,
        ),
        Section(
            "capture",
            "software D405 frame -> messages (fixed counts)",
            lambda k: _py("beltgrip.bench.capture"),
            60,
        ),
        Section(
            "closed_loop",
            "simulator + perception + controller in-process, one trial",
            lambda k: _py(
                "beltgrip.bench.closed_loop",
                "--objects",
                "square",
                "--methods",
                "proposed",
                "--timeout-s",
                f"{max(1.0, 10.0 * k):g}",
            ),
            60,
        ),
        # not in the default run (ten real-time runs of the hardware-in-the-loop
        # pipeline, ~3 min on 2 cores): --only hil --budget-s 600
        Section(
            "hil",
            "the hardware-in-the-loop pipeline as shipped (hil.toml, recorder on), the "
            "square 10 times (optional: ~3 min; run with --only hil --budget-s 600)",
            lambda k: _py("beltgrip.bench.hil", "--runs", str(_n(10, k, 2))),
            600,
            default=False,
        ),
        # not in the default run (three graphs as long as e2e's: ours without the
        # recorder, dora's without and with it): --only e2e,dora --budget-s 600
        Section(
            "dora",
            "the e2e graph on dora-rs 1.1, with its recorder and without, beside ours "
            "(optional: skipped without dora-rs; run with --only e2e,dora --budget-s 600)",
            lambda k: _py("beltgrip.bench.dora", *_e2e_args(k)),
            330,
            default=False,
        ),
    )
}


def parse_json_output(text: str) -> Any:
    """The JSON document a script printed (its first `{` or `[` to the end)."""
    starts = [i for i in (text.find("{"), text.find("[")) if i >= 0]
    if not starts:
        raise ValueError("no JSON in the output")
    obj, _ = json.JSONDecoder().raw_decode(text[min(starts) :])
    return obj


def run_section(sec: Section, scale: float, time_left_s: float) -> dict[str, Any]:
    """One child benchmark: {"ok", "wall_s", "result" | "error" | "skipped", "command"}.

    A child that prints only {"skipped": why} could not run here (an optional section
    whose dependency is missing): ok, with `skipped` and no `result`."""
    argv = sec.argv(scale)
    own = sec.timeout_s * max(scale, 0.2) + 30.0
    limit = max(5.0, min(own, time_left_s))
    t0 = time.monotonic()
    rec: dict[str, Any] = {"what": sec.what, "command": " ".join(["python"] + argv[1:])}
    try:
        p = subprocess.run(argv, capture_output=True, text=True, timeout=limit)
    except subprocess.TimeoutExpired:
        why = "" if limit >= own else " (what was left of the run's budget: raise --budget-s)"
        rec.update(ok=False, error=f"did not finish within {limit:.0f} s{why}")
        rec["wall_s"] = round(time.monotonic() - t0, 1)
        return rec
    rec["wall_s"] = round(time.monotonic() - t0, 1)
    if p.returncode != 0:
        rec.update(ok=False, error=f"exit {p.returncode}: {(p.stderr or p.stdout)[-1500:]}")
        return rec
    try:
        result = parse_json_output(p.stdout)
    except ValueError as exc:
        rec.update(ok=False, error=f"output not JSON ({exc}): {p.stdout[-500:]}")
        return rec
    if isinstance(result, dict) and set(result) == {"skipped"}:
        # an optional section that cannot run here (dora without dora-rs): not a failure,
        # and no figure
        rec.update(ok=True, skipped=str(result["skipped"]))
    else:
        rec.update(ok=True, result=result)
    return rec


# -- the evaluation's trial rate ---------------------------------------------------------------
def run_suite(
    only: list[str] | None = None,
    scale: float = 1.0,
    budget_s: float = 290.0,
    progress: TextIO | None = sys.stderr,
) -> dict[str, Any]:
    """Run the sections in order within `budget_s`; the whole document."""
    names = only or [n for n, sec in SECTIONS.items() if sec.default]
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        raise ValueError(f"unknown section(s) {unknown}; known: {', '.join(SECTIONS)}")
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    t0 = time.monotonic()
    doc: dict[str, Any] = {
        "machine": {
            "cpu": cpu_model(),
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "loadavg_before": [round(x, 2) for x in os.getloadavg()],
        },
        "scale": scale,
        "sections": {},
    }
    for name in names:
        left = budget_s - (time.monotonic() - t0)
        if left < 5:
            why = f"skipped: the {budget_s:.0f} s budget is spent"
            doc["sections"][name] = {"ok": False, "error": why}
            continue
        if progress:
            print(f"bench: {name} ...", file=progress, flush=True)
        doc["sections"][name] = run_section(SECTIONS[name], scale, left)
    doc["machine"]["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    doc["targets"] = targets(doc["sections"])
    doc["wall_s"] = round(time.monotonic() - t0, 1)
    return doc


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(ap)
    a = ap.parse_args(argv)
    return run_from_args(a)


def add_arguments(ap: Any) -> None:
    ap.add_argument(
        "--only",
        default="",
        help="comma-separated sections to run (default all but dora and hil): "
        + ", ".join(SECTIONS),
    )
    ap.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="multiply repetition counts (frames, cycles, seconds); 1.0 fits in 5 minutes "
        "on 2 cores, 0.05 is a smoke test",
    )
    ap.add_argument(
        "--budget-s",
        type=float,
        default=290.0,
        help="stop starting sections after this many seconds (default 290)",
    )
    ap.add_argument("--out", default="", help="also write the JSON to this file")
    ap.add_argument("--no-table", action="store_true", help="JSON only (no table on stderr)")


def run_from_args(a: Any) -> int:
    only = [x.strip() for x in a.only.split(",") if x.strip()] or None
    try:
        doc = run_suite(only, a.scale, a.budget_s, None if a.no_table else sys.stderr)
    except ValueError as exc:
        print(f"beltgrip bench: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(doc, indent=2)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")
    if not a.no_table:
        print_table(doc, sys.stderr)
    return 0 if all(v.get("ok") for v in doc["sections"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""Every benchmark of the project in one run: JSON on stdout, a readable table on stderr.

    python -m beltgrip.bench.suite [--scale 1.0] [--only perception,e2e,...] [--out F]

Each section runs the area's own benchmark script (beltgrip/bench/<area>.py) as a child
process, one after another (never two at once: they would measure each other), and takes
the JSON it prints. A child keeps its own settings (perception pins itself to one CPU and
OpenCV to one thread) without changing the others'. `--scale` multiplies the repetition
counts (frames, cycles, seconds); 1.0 is sized so the whole run stays under 5 minutes on a
2-core machine. A section that fails or overruns its time limit is reported with its error
and the rest still run.

Shared machines are noisy: the scripts report medians and p99 over many repetitions, every
ratio is against a baseline measured in the same run (plain OpenCV beside perception, the
in-process floor beside the bus, the raw disk beside the recorder, the wire time beside the
motor bridge), and the load average before and after is in the output.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

# Targets of the real-time issue (#20), each against a baseline of the same run: the bus
# path within 1 ms of the in-process floor at p50 and twice it at p99; perception at a
# quarter of a plain full-frame OpenCV pass; the recorder losing nothing at 90 fps colour
# + depth on 30 % of a core. (The simulator's 50x real time target was dropped by #22.)
TARGET_E2E_P50_ABOVE_FLOOR_MS = 1.0
TARGET_E2E_P99_OVER_FLOOR = 2.0
TARGET_PERCEPTION_OVER_OPENCV = 0.25
TARGET_RECORDER_CORE_FRACTION = 0.30

# The evaluation's trial-rate figure: short trials (to `EVAL_GOAL_DEG`) of two samples.
EVAL_GOAL_DEG = 20.0
EVAL_OBJECTS = ("square", "rectangle")
FULL_TRIAL_DEG = 360.0
# A trial whose controller stops within its goal tolerance short of the goal runs on until
# the simulator's timeout (120 simulated s in sim.toml): one such trial would be most of
# this section's time. The bench's copy of sim.toml ends trials after this many simulated
# seconds instead; outcomes are reported, so a timed-out trial is visible.
EVAL_TIMEOUT_S = 8.0


@dataclass(frozen=True)
class Section:
    name: str
    what: str
    argv: Callable[[float], list[str]]  # the child's arguments at a scale
    timeout_s: float  # at scale 1


def _n(base: float, scale: float, least: int) -> int:
    return max(least, int(round(base * scale)))


def _py(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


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
            lambda k: _py(
                "beltgrip.bench.e2e",
                "--seconds",
                f"{max(1.0, 12.0 * k):g}",
                "--warmup",
                f"{max(0.5, 2.0 * min(k, 1.0)):g}",
                "--pool",
                str(_n(90, min(k, 1.0), 10)),
            ),
            150,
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
            lambda k: _py("beltgrip.bench.suite", "--eval-child", str(_n(4, k, 1))),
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
    """One child benchmark: {"ok", "wall_s", "result" | "error", "command"}."""
    argv = sec.argv(scale)
    limit = max(5.0, min(sec.timeout_s * max(scale, 0.2) + 30.0, time_left_s))
    t0 = time.monotonic()
    rec: dict[str, Any] = {"what": sec.what, "command": " ".join(["python"] + argv[1:])}
    try:
        p = subprocess.run(argv, capture_output=True, text=True, timeout=limit)
    except subprocess.TimeoutExpired:
        rec.update(ok=False, error=f"did not finish within {limit:.0f} s")
        rec["wall_s"] = round(time.monotonic() - t0, 1)
        return rec
    rec["wall_s"] = round(time.monotonic() - t0, 1)
    if p.returncode != 0:
        rec.update(ok=False, error=f"exit {p.returncode}: {(p.stderr or p.stdout)[-1500:]}")
        return rec
    try:
        rec.update(ok=True, result=parse_json_output(p.stdout))
    except ValueError as exc:
        rec.update(ok=False, error=f"output not JSON ({exc}): {p.stdout[-500:]}")
    return rec


# -- the evaluation's trial rate ---------------------------------------------------------------
def eval_rate(trials_per_object: int, jobs_list: tuple[int, ...] = (1, 2)) -> dict[str, Any]:
    """Trials per minute of `run_grid` (the `beltgrip eval` engine) at each --jobs.

    Short trials (goal EVAL_GOAL_DEG) keep this section to seconds; they are not the
    paper's 360-degree trials. What is measured: wall time of the grid, trials and frames.
    The full-trial figure is an EXTRAPOLATION, labelled as such: measured frames per wall
    second (all trials, worker start-up included) divided by 360 times the frames per
    degree of the successful trials. A short trial's frames include the ramp-up from rest,
    which a full trial has once, so frames per degree are overstated and the extrapolated
    rate errs low."""
    import tomllib

    from beltgrip.eval.experiment import grid, run_grid
    from beltgrip.eval.report import split_errors
    from beltgrip.pipeline import PIPELINES_DIR

    doc = tomllib.loads((PIPELINES_DIR / "sim.toml").read_text())
    doc["hand"] = str((PIPELINES_DIR / doc.get("hand", "hand.toml")).resolve())
    doc["nodes"]["sim"]["params"].setdefault("sim", {})["timeout_s"] = EVAL_TIMEOUT_S
    out: dict[str, Any] = {
        "goal_deg": EVAL_GOAL_DEG,
        "objects": list(EVAL_OBJECTS),
        "trials_per_object": trials_per_object,
        "trial_timeout_sim_s": EVAL_TIMEOUT_S,
        "jobs": {},
    }
    for jobs in jobs_list:
        specs = grid(["proposed"], list(EVAL_OBJECTS), ["large"], trials_per_object, 0)
        with tempfile.TemporaryDirectory(prefix="beltgrip-bench-eval-") as d:
            pipeline = Path(d) / "sim.json"
            pipeline.write_text(json.dumps(doc))
            t0 = time.monotonic()
            recs = run_grid(specs, Path(d), str(pipeline), jobs=jobs, goal_deg=EVAL_GOAL_DEG)
            wall = time.monotonic() - t0
        recs, errored = split_errors(recs)
        if errored:  # an errored trial has no frames or angle: never a figure
            msg = errored[0].get("error", "")
            raise RuntimeError(f"{len(errored)} of the benchmark's trials errored: {msg}")
        frames = sum(r["frames"] for r in recs)
        sim_s = sum(r["duration_s"] for r in recs)
        ok = [r for r in recs if r["outcome"] == "success"]
        turned = sum(abs(r["final_angle_deg"]) for r in ok)
        fps = frames / wall
        frames_per_deg = sum(r["frames"] for r in ok) / turned if turned > 0 else math.nan
        out["jobs"][str(jobs)] = {
            "trials": len(recs),
            "outcomes": [r["outcome"] for r in recs],
            "wall_s": round(wall, 2),
            "trials_per_min_short": round(len(recs) / wall * 60, 1),
            "frames": frames,
            "frames_per_wall_s": round(fps, 1),
            "sim_s_per_wall_s": round(sim_s / wall, 2),
            "extrapolated_360deg_trials_per_min": round(
                fps / (frames_per_deg * FULL_TRIAL_DEG) * 60, 2
            )
            if turned > 0
            else None,
        }
    return out


# -- targets and the table -----------------------------------------------------------------
def _get(d: Any, *path: str) -> Any:
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


def targets(sections: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Each target of the issue: the measured value and whether it is met (None: not run)."""
    res = {k: v.get("result") for k, v in sections.items() if v.get("ok")}
    t: dict[str, dict[str, Any]] = {}
    per = res.get("perception")
    if per:
        ratio = per["perception"]["p50_ms"] / per["baseline_full_frame"]["p50_ms"]
        t["perception_p50<=0.25x_opencv"] = {
            "value": round(ratio, 3),
            "met": ratio <= TARGET_PERCEPTION_OVER_OPENCV,
        }
    else:
        t["perception_p50<=0.25x_opencv"] = {"value": None, "met": None}
    ph = _get(res.get("e2e"), "phases", "90fps")
    fl = _get(res.get("e2e"), "floor_in_process", "90fps", "with_codec")
    if ph is not None and fl is not None and ph["frame_to_command"].get("n"):
        f = ph["frame_to_command"]
        lost = ph["lost_at_perception"] + ph["lost_at_controller"]
        rec_lost = res["e2e"].get("lost_at_recorder")
        t["e2e_90fps_within_floor+1ms_p50_2x_p99_0_lost"] = {
            "value": {
                "p50_ms": f["p50_ms"],
                "floor_p50_ms": fl["p50_ms"],
                "p99_ms": f["p99_ms"],
                "floor_p99_ms": fl["p99_ms"],
                "unanswered": lost,
                "lost_at_recorder": rec_lost,
            },
            "met": f["p50_ms"] <= fl["p50_ms"] + TARGET_E2E_P50_ABOVE_FLOOR_MS
            and f["p99_ms"] <= TARGET_E2E_P99_OVER_FLOOR * fl["p99_ms"]
            and lost == 0
            and rec_lost == 0,
        }
    else:
        t["e2e_90fps_within_floor+1ms_p50_2x_p99_0_lost"] = {"value": None, "met": None}
    runs = _get(res.get("recorder"), "runs") or []
    paced = [r for r in runs if r.get("paced_fps")]
    if paced:
        worst = max(r["cpu_s"] / r["seconds_incl_close"] for r in paced)
        lost = [r["lost"] for r in paced]
        t["recorder_0_lost_at_90fps_colour_depth_<=30%_core"] = {
            "value": {"lost": lost, "core_fraction": round(worst, 3)},
            "met": all(x == 0 for x in lost) and worst <= TARGET_RECORDER_CORE_FRACTION,
        }
    else:
        t["recorder_0_lost_at_90fps_colour_depth_<=30%_core"] = {"value": None, "met": None}
    return t


def table_rows(doc: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(figure, value, beside it) rows for the readable table."""
    s = {k: v.get("result") for k, v in doc["sections"].items() if v.get("ok")}
    rows: list[tuple[str, str, str]] = []
    if p := s.get("perception"):
        a, b = p["perception"], p["baseline_full_frame"]
        rows.append(
            (
                "perception ms/frame p50 / p99",
                f"{a['p50_ms']:.3f} / {a['p99_ms']:.3f}",
                f"plain OpenCV {b['p50_ms']:.3f} / {b['p99_ms']:.3f} ({p['speedup_p50']}x)",
            )
        )
    if c := s.get("controller"):
        for m, v in c.get("contour_200", {}).items():
            rows.append(
                (
                    f"controller {m} us/step p50 / p99",
                    f"{v['median_ms'] * 1e3:.0f} / {v['p99_ms'] * 1e3:.0f}",
                    "200-point contour",
                )
            )
    if e := s.get("e2e"):
        for name, ph in e["phases"].items():
            f = ph["frame_to_command"]
            fl = _get(e, "floor_in_process", name, "with_codec") or {}
            lost = ph["lost_at_perception"] + ph["lost_at_controller"]
            rows.append(
                (
                    f"e2e {name} ms p50 / p99 / max, lost",
                    f"{f.get('p50_ms')} / {f.get('p99_ms')} / {f.get('max_ms')}, {lost}",
                    f"in-process floor {fl.get('p50_ms')} / {fl.get('p99_ms')}; "
                    f"{_get(ph, 'slow_runs', 'frames_over')} frames > 20 ms in "
                    f"{_get(ph, 'slow_runs', 'episodes')} runs",
                )
            )
        rows.append(("e2e lost at recorder (all rates)", str(e.get("lost_at_recorder")), ""))
        last = list(e["phases"])[-1] if e["phases"] else None
        st = _get(e, "phases", last, "stages", "stages") if last else None
        for stage, v in (st or {}).items():
            rows.append(
                (f"  {last} stage {stage} ms p50 / p99", f"{v['p50_ms']} / {v['p99_ms']}", "")
            )
    if r := s.get("recorder"):
        raw = _get(s.get("io"), "write_fsync_MB_s_median")
        for run in r["runs"]:
            rows.append(
                (
                    f"recorder {run['images']} {'90 fps' if run['paced_fps'] else 'unpaced'}"
                    " lost, MB/s, CPU",
                    f"{run['lost']}, file {run['file_MB_s']} (in {run['input_MB_s']}), "
                    f"{run['cpu_s'] / run['seconds_incl_close'] * 100:.0f}% of a core",
                    f"raw disk {raw} MB/s (write+fsync)" if raw else "",
                )
            )
    if r := s.get("recorder"):
        budget = r.get("budget_core_fraction")
        for c in r.get("compressions", []):
            rows.append(
                (
                    f"recorder noisy 90 fps {c['compression']} {c['level']}: ratio, CPU",
                    f"{c['compression_ratio']}x, {c['core_fraction'] * 100:.0f}% of a core",
                    f"lost {c['lost']}; file {c['file_MB_s']} MB/s; budget {budget}",
                )
            )
    if sim := s.get("sim"):
        for name, o in sim["objects"].items():
            rows.append(
                (
                    f"sim {name} x real time (wall / CPU)",
                    f"{o['realtime_factor']} / {o['realtime_factor_cpu']}",
                    f"physics {o['physics_ms']} ms + render {o['render_ms']} ms per frame",
                )
            )
    if ev := s.get("eval"):
        for jobs, v in ev["jobs"].items():
            rows.append(
                (
                    f"eval --jobs {jobs} trials/min",
                    f"{v['trials_per_min_short']} ({ev['goal_deg']:g} deg trials)",
                    f"~{v['extrapolated_360deg_trials_per_min']} for 360 deg (extrapolated)",
                )
            )
    if mb := s.get("motor_bridge"):
        rows.append(
            (
                "motor bridge cycle ms p50 / p99",
                f"{mb['cycle']['median_ms']} / {mb['cycle']['p99_ms']}",
                f"wire time at {mb['baud']} baud "
                f"{mb['wire_limit_ms']['sync_read_plus_bridge_bulk_write']} ms",
            )
        )
    if cap := s.get("capture"):
        for k, v in cap.items():
            rows.append(
                (
                    f"capture {k} ms p50 / p99",
                    f"{v['read_ms_p50']:.3f} / {v['read_ms_p99']:.3f}",
                    "",
                )
            )
    if cl := s.get("closed_loop"):
        for tr in cl:
            rows.append(
                (
                    "closed loop in-process sim s / wall s",
                    f"{tr['sim_s']} / {tr['wall_s']}",
                    f"{tr['object']} {tr['method']}: {tr['outcome']}",
                )
            )
    for name, v in doc["sections"].items():
        if not v.get("ok"):
            rows.append((f"{name}: FAILED", v.get("error", "")[:80], ""))
    for name, t in doc["targets"].items():
        met = {True: "met", False: "MISSED", None: "not measured"}[t["met"]]
        rows.append((f"target {name}", met, json.dumps(t["value"])))
    return rows


def print_table(doc: dict[str, Any], out: TextIO) -> None:
    rows = table_rows(doc)
    w0 = max((len(r[0]) for r in rows), default=10)
    w1 = max((len(r[1]) for r in rows), default=10)
    m = doc["machine"]
    print(
        f"beltgrip bench: {m['cpu_count']} CPUs, load {m['loadavg_before']} -> "
        f"{m['loadavg_after']}, {doc['wall_s']} s",
        file=out,
    )
    for a, b, c in rows:
        print(f"{a:<{w0}}  {b:<{w1}}  {c}", file=out)


def run_suite(
    only: list[str] | None = None,
    scale: float = 1.0,
    budget_s: float = 290.0,
    progress: TextIO | None = sys.stderr,
) -> dict[str, Any]:
    """Run the sections in order within `budget_s`; the whole document."""
    names = only or list(SECTIONS)
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        raise ValueError(f"unknown section(s) {unknown}; known: {', '.join(SECTIONS)}")
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    t0 = time.monotonic()
    doc: dict[str, Any] = {
        "machine": {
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
    ap.add_argument("--eval-child", type=int, default=0, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.eval_child:
        print(json.dumps(eval_rate(a.eval_child), indent=2))
        return 0
    return run_from_args(a)


def add_arguments(ap: Any) -> None:
    ap.add_argument(
        "--only",
        default="",
        help=f"comma-separated sections to run (default all): {', '.join(SECTIONS)}",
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

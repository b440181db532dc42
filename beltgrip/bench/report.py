"""The bench's verdicts and its table: each target of the issues against the same run's
baseline (`targets`), and the readable rows printed on stderr (`table_rows`). A section
that was skipped (`skipped`: why) gives no figure and its target is "not measured"."""

from __future__ import annotations

import json
from typing import Any, TextIO

# Targets of the real-time issue (#20), each against a baseline of the same run: the bus
# path within 1 ms of the in-process floor at p50 and twice it at p99; perception at a
# quarter of a plain full-frame OpenCV pass; the recorder losing nothing at 90 fps colour
# + depth on 30 % of a core. (The simulator's 50x real time target was dropped by #22.)
TARGET_E2E_P50_ABOVE_FLOOR_MS = 1.0
TARGET_E2E_P99_OVER_FLOOR = 2.0
TARGET_PERCEPTION_OVER_OPENCV = 0.25
TARGET_RECORDER_CORE_FRACTION = 0.30
# ... and, where dora-rs is installed (the dora section, beltgrip/bench/dora.py), our bus
# faster than dora-rs on the same graph at p50 and at p99, at every rate both measured:
# with the recorder beside the loop (as on the robot: the e2e section against the dora
# graph with its recorder), and both without one (the dora section's own pair).
DORA_TARGET = "e2e_faster_than_dora_p50_and_p99_every_rate"
DORA_TARGET_NO_RECORDER = "e2e_no_recorder_faster_than_dora_p50_and_p99_every_rate"
# ... and, run when named (the hil section, beltgrip/bench/hil.py): the hardware-in-the-loop
# pipeline as shipped, recorder on, turning the square in 9 of 10 runs with each run's
# command latency p95 within one frame period.
HIL_TARGET = "hil_9_of_10_turn_p95_within_a_frame"
TARGET_HIL_SUCCESS_SHARE = 0.9


def _world_kept(h: dict[str, Any]) -> str:
    """The hil row's clause on the runs whose world kept real time; nothing for a summary
    from before each run carried its world's timing (2026-12-25)."""
    if "runs_world_kept_real_time" not in h:
        return ""
    return (
        f"the world kept real time in {h['runs_world_kept_real_time']} (p95 within a frame "
        f"in {h['runs_world_kept_real_time_with_p95_within_a_period']} of those); "
    )


def versus_hil(summary: dict[str, Any] | None) -> dict[str, Any]:
    """The hil section's summary (beltgrip/bench/hil.py) against its target; beside the
    verdict, not in it, the loop's own share of the latency (hil.latency_split)."""
    if not summary or not summary.get("runs"):
        return {"value": None, "met": None}
    n = summary["runs"]
    keys = (
        "runs",
        "successes",
        "latency_p95_ms_range",
        "runs_with_p95_within_a_period",
        "loop_p95_ms_range",
        "runs_with_loop_p95_within_a_period",
        "runs_with_slips",
    )
    return {
        "value": {k: summary.get(k) for k in keys},
        "met": summary["successes"] >= TARGET_HIL_SUCCESS_SHARE * n
        and summary["runs_with_p95_within_a_period"] == n,
    }


def versus_dora(e2e: dict[str, Any] | None, dora: dict[str, Any] | None) -> dict[str, Any]:
    """Ours (the e2e section) against dora-rs (the dora section) on the same frames, rate
    by rate: each p50 / p99 and whether ours is lower at both; `met` only where both
    measured every rate they share and both ran the same graph, each with a recorder or
    each without (None: not measured)."""
    with_recorder = ((e2e or {}).get("recorder"), (dora or {}).get("recorder"))
    if with_recorder[0] is not with_recorder[1]:
        return {"value": None, "met": None}
    ours, theirs = (e2e or {}).get("phases") or {}, (dora or {}).get("phases") or {}
    value: dict[str, Any] = {}
    met: bool | None = None
    for name in [n for n in ours if n in theirs]:
        a, b = ours[name]["frame_to_command"], theirs[name]["frame_to_command"]
        if not a.get("n") or not b.get("n"):
            return {"value": value or None, "met": None}
        faster = a["p50_ms"] < b["p50_ms"] and a["p99_ms"] < b["p99_ms"]
        value[name] = {
            "ours_p50_ms": a["p50_ms"],
            "dora_p50_ms": b["p50_ms"],
            "ours_p99_ms": a["p99_ms"],
            "dora_p99_ms": b["p99_ms"],
            "ours_faster_at_both": faster,
        }
        met = faster if met is None else met and faster
    if value:
        value["with_recorder"] = with_recorder[0]
    return {"value": value or None, "met": met}


def _get(d: Any, *path: str) -> Any:
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


def _unanswered(phase: dict[str, Any]) -> int:
    """A phase's frames without a command: `lost_at_controller` counts every one, those
    lost at perception too (so the two are never added)."""
    return phase["lost_at_controller"]


def _versus_floor(e2e: dict[str, Any] | None, key: str) -> dict[str, Any]:
    """The 90 fps path against the in-process floor `key` of the same run."""
    ph = _get(e2e, "phases", "90fps")
    fl = _get(e2e, "floor_in_process", "90fps", key)
    if e2e is None or ph is None or fl is None or not ph["frame_to_command"].get("n"):
        return {"value": None, "met": None}
    f = ph["frame_to_command"]
    lost = _unanswered(ph)
    rec_lost = e2e.get("lost_at_recorder")
    return {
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
    # The floor (`with_codec`, hot caches), and beside it the same target against
    # the floor paced at the camera's rate (`paced_with_codec`, beltgrip/bench/e2e.floor):
    # what an in-process pipeline fed by the camera takes, which the bus can be held to.
    for name, key in (
        ("e2e_90fps_within_floor+1ms_p50_2x_p99_0_lost", "with_codec"),
        ("e2e_90fps_within_paced_floor+1ms_p50_2x_p99_0_lost", "paced_with_codec"),
    ):
        t[name] = _versus_floor(res.get("e2e"), key)
        # beside it, not in it: the three hops alone in raw Zenoh in the same run
        # (bench/bus_floor.py), the least any pipeline of separate processes here takes
        bus = _get(res.get("bus_floor"), "phases", "90fps", "frame_to_reply")
        if t[name]["value"] is not None and bus and bus.get("n"):
            t[name]["value"]["bus_alone_p50_ms"] = bus["p50_ms"]
            t[name]["value"]["bus_alone_p99_ms"] = bus["p99_ms"]
    if skipped := sections.get("dora", {}).get("skipped"):
        t[DORA_TARGET] = {"value": {"skipped": skipped}, "met": None}
        t[DORA_TARGET_NO_RECORDER] = {"value": {"skipped": skipped}, "met": None}
    else:
        d = res.get("dora")
        t[DORA_TARGET] = versus_dora(res.get("e2e"), d)
        t[DORA_TARGET_NO_RECORDER] = versus_dora(
            _get(d, "ours_without_recorder"), _get(d, "without_recorder")
        )
    t[HIL_TARGET] = versus_hil(_get(res.get("hil"), "summary"))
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
        if w := p.get("window_segmentation"):
            rows.append(
                (
                    "  of which segmenting the window, p50",
                    f"{w['p50_ms']:.3f}",
                    f"{p['window_segmentation_vs_baseline_p50']}x plain OpenCV; window "
                    f"{p['window_area_of_frame_p50']:.0%} of the frame",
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
            paced = _get(e, "floor_in_process", name, "paced_with_codec") or {}
            lost = _unanswered(ph)
            rows.append(
                (
                    f"e2e {name} ms p50 / p99 / max, lost",
                    f"{f.get('p50_ms')} / {f.get('p99_ms')} / {f.get('max_ms')}, {lost}",
                    f"in-process floor {fl.get('p50_ms')} / {fl.get('p99_ms')}, paced "
                    f"{paced.get('p50_ms')} / {paced.get('p99_ms')}; "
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
    if b := s.get("bus_floor"):
        for name, ph in b["phases"].items():
            f = ph["frame_to_reply"]
            rows.append(
                (
                    f"bus alone {name} ms p50 / p99 / max, lost",
                    f"{f.get('p50_ms')} / {f.get('p99_ms')} / {f.get('max_ms')}, "
                    f"{ph['unanswered']}",
                    "raw Zenoh, the e2e graph's 3 hops: no codec, no work, no recorder",
                )
            )
    if d := s.get("dora"):
        pairs = (  # (dora's run, ours on the same graph, the row's words)
            (d, s.get("e2e"), "recorder on"),
            (d.get("without_recorder"), d.get("ours_without_recorder"), "without recorder"),
        )
        for theirs, ours, label in pairs:
            for name, ph in ((theirs or {}).get("phases") or {}).items():
                f = ph["frame_to_command"]
                o = _get(ours, "phases", name, "frame_to_command") or {}
                beside = "ours not run"
                if o.get("n") and f.get("n"):
                    faster = o["p50_ms"] < f["p50_ms"] and o["p99_ms"] < f["p99_ms"]
                    beside = (
                        f"ours {o['p50_ms']} / {o['p99_ms']}"
                        f" ({'ours faster at both' if faster else 'not faster at both'})"
                    )
                rows.append(
                    (
                        f"dora-rs {name} {label} ms p50 / p99 / max, lost",
                        f"{f.get('p50_ms')} / {f.get('p99_ms')} / {f.get('max_ms')}, "
                        f"{_unanswered(ph)}",
                        beside,
                    )
                )
    if r := s.get("recorder"):
        raw = _get(s.get("io"), "write_fsync_MB_s_median")
        for run in r["runs"]:
            notes = [f"raw disk {raw} MB/s (write+fsync)"] if raw else []
            notes += [
                f"{n} chunks stored {why}"
                for why, n in sorted(run.get("stored_chunks", {}).items())
            ]
            rows.append(
                (
                    f"recorder {run['images']} {'90 fps' if run['paced_fps'] else 'unpaced'}"
                    " lost, MB/s, ratio, CPU",
                    f"{run['lost']}, file {run['file_MB_s']} (in {run['input_MB_s']}), "
                    f"{run['compression_ratio']}x, "
                    f"{run['cpu_s'] / run['seconds_incl_close'] * 100:.0f}% of a core",
                    "; ".join(notes),
                )
            )
        budget = r.get("budget_core_fraction")
        for c in r.get("compressions", []):
            hl = c.get("zstd_hash_log")  # absent in figures from before it was compared
            table = f" hash {hl}" if hl else ""
            rows.append(
                (
                    f"recorder noisy 90 fps {c['compression']} {c['level']}{table}: ratio, CPU",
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
    if (h := _get(s.get("hil"), "summary")) is not None:
        rows.append(
            (
                f"hil {h['runs']} runs: turned, p95 ms, within a frame",
                f"{h['successes']}, {h['latency_p95_ms_range']}, "
                f"{h['runs_with_p95_within_a_period']}",
                f"the loop's own share: p95 {h.get('loop_p95_ms_range')}, within a frame in "
                f"{h.get('runs_with_loop_p95_within_a_period')}; "
                + _world_kept(h)
                + f"probe {_get(h, 'machine_probe', 'held_physics_cpu_ms')} ms",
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
            if ph := tr.get("physics_cpu_ms"):
                rows.append(
                    (
                        "  its physics, CPU ms a frame p50 / p95 / max",
                        f"{ph['p50']} / {ph['p95']} / {ph['max']}",
                        f"{ph['frames_over_a_period']} frames over a control period",
                    )
                )
    for name, v in doc["sections"].items():
        if not v.get("ok"):
            rows.append((f"{name}: FAILED", v.get("error", "")[:80], ""))
        elif v.get("skipped"):
            rows.append((f"{name}: skipped", v["skipped"], ""))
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
        f"beltgrip bench: {m.get('cpu', 'CPU ?')}, {m['cpu_count']} CPUs, load "
        f"{m['loadavg_before']} -> "
        f"{m['loadavg_after']}, {doc['wall_s']} s",
        file=out,
    )
    for a, b, c in rows:
        print(f"{a:<{w0}}  {b:<{w1}}  {c}", file=out)

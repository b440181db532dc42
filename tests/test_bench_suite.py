"""`beltgrip bench` smoke tests: it runs with a tiny budget and prints valid JSON.

No timing is asserted: a benchmark measures, a test asserts behaviour (the command runs,
its output is a JSON document with the sections asked for, errors are clear).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest
from test_control_controller import hand_state

from beltgrip.bench import bus_floor, e2e_camera, hil, pacing, report, stages, suite
from beltgrip.bench.recorder import COMPARED


def _module(module: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """`python -m module args` as a user runs it, its output captured."""
    return subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout
    )


def _bench(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return _module("beltgrip.cli", "bench", *args, timeout=timeout)


def test_bench_tiny_budget_prints_json_and_table(tmp_path) -> None:
    out = tmp_path / "figures.json"
    p = _bench("--only", "io,sim,motor_bridge,recorder", "--scale", "0.02", "--out", str(out))
    assert p.returncode == 0, p.stderr[-3000:]
    doc = json.loads(p.stdout)
    assert json.loads(out.read_text()) == doc
    assert list(doc["sections"]) == ["io", "sim", "motor_bridge", "recorder"]
    for name, sec in doc["sections"].items():
        assert sec["ok"], (name, sec)
    assert doc["sections"]["io"]["result"]["write_fsync_MB_s_median"] > 0
    assert set(doc["sections"]["sim"]["result"]["objects"]) == {
        "circle",
        "square",
        "l_angle",
        "star",
        "pear",
    }
    assert doc["sections"]["motor_bridge"]["result"]["cycles"] == 100
    # targets not run are "not measured", never a pass
    assert doc["targets"]["perception_p50<=0.25x_opencv"]["met"] is None
    assert doc["targets"]["e2e_90fps_within_floor+1ms_p50_2x_p99_0_lost"]["met"] is None
    assert doc["targets"]["e2e_90fps_within_paced_floor+1ms_p50_2x_p99_0_lost"]["met"] is None
    rec = doc["targets"]["recorder_0_lost_at_90fps_colour_depth_<=30%_core"]
    assert rec["met"] in (True, False) and len(rec["value"]["lost"]) == 2
    # the compression the recorder's default is chosen by, each measured
    compared = doc["sections"]["recorder"]["result"]["compressions"]
    assert [(c["compression"], c["level"], c["zstd_hash_log"] or 0) for c in compared] == list(
        COMPARED
    )
    assert all(c["core_fraction"] > 0 and c["compression_ratio"] >= 1 for c in compared)
    # the readable table on stderr names the figures
    assert "sim square x real time" in p.stderr
    assert re.search(r"target perception_p50<=0.25x_opencv\s+not measured", p.stderr)
    assert "recorder noisy 90 fps none 0: ratio, CPU" in p.stderr
    assert "recorder noisy 90 fps zstd 1 hash 10: ratio, CPU" in p.stderr


def test_recorder_bench_takes_the_match_table_and_names_a_bad_one() -> None:
    def bench(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "beltgrip.bench.recorder", "--no-compare", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120)

    p = bench("--seconds", "0.2", "--hash-log", "0")
    assert p.returncode == 0, p.stderr[-2000:]
    runs = json.loads(p.stdout)["runs"]
    assert [r["zstd_hash_log"] for r in runs] == [0, 0, 0]  # the level's own table
    bad = bench("--hash-log", "3")
    assert bad.returncode == 2 and "zstd_hash_log must be 0 or 6..30, got 3" in bad.stderr
    assert bad.stdout == ""


def test_bench_unknown_section_is_a_clear_error() -> None:
    p = _bench("--only", "perception,warp_drive", timeout=30)
    assert p.returncode == 2
    assert "warp_drive" in p.stderr and "known:" in p.stderr
    assert p.stdout == ""


def test_failed_section_is_reported_not_fatal(monkeypatch) -> None:
    bad = suite.Section("io", "a child that fails", lambda k: [sys.executable, "-c", "1/0"], 10)
    monkeypatch.setitem(suite.SECTIONS, "io", bad)
    doc = suite.run_suite(["io"], scale=1.0, progress=None)
    sec = doc["sections"]["io"]
    assert sec["ok"] is False and "ZeroDivisionError" in sec["error"]
    assert any(r[0] == "io: FAILED" for r in report.table_rows(doc))


def test_a_section_cut_by_the_budget_says_so(monkeypatch) -> None:
    """Cut short by what is left of the run's budget, not its own limit: the error says
    which, so the user raises --budget-s rather than suspecting the section."""
    argv = [sys.executable, "-c", "import time; time.sleep(60)"]
    slow = suite.Section("io", "a child that outlasts the budget", lambda k: argv, 100)
    monkeypatch.setitem(suite.SECTIONS, "io", slow)
    doc = suite.run_suite(["io"], scale=1.0, budget_s=6.0, progress=None)
    sec = doc["sections"]["io"]
    assert sec["ok"] is False and "raise --budget-s" in sec["error"], sec


def test_parse_json_output_skips_leading_lines() -> None:
    assert suite.parse_json_output('log line\n{"a": [1, 2]}\n') == {"a": [1, 2]}
    assert suite.parse_json_output("[1]") == [1]
    with pytest.raises(ValueError, match="no JSON"):
        suite.parse_json_output("nothing here")


def test_e2e_plan_and_playback() -> None:
    phases = pacing.plan([30.0, 90.0], seconds=2.0, warmup_s=1.0)
    assert [p["name"] for p in phases] == ["warmup", "30fps", "90fps"]
    assert [p["count"] for p in phases] == [30, 60, 180]
    assert [p["first_seq"] for p in phases] == [0, 30, 90]  # seq runs on across phases
    order = e2e_camera.playback_order(4, 10)
    assert order == [0, 1, 2, 3, 2, 1, 0, 1, 2, 3]  # back and forth, never a jump
    assert all(abs(a - b) == 1 for a, b in zip(order, order[1:], strict=False))
    with pytest.raises(ValueError):
        pacing.plan([0.0], seconds=1.0, warmup_s=0.0)
    with pytest.raises(ValueError):
        e2e_camera.playback_order(0, 3)


def test_paced_frames_feed_both_bench_graphs_the_same_frames() -> None:
    """What the bench camera and the dora graph's camera send: the pool in playback
    order, each frame's hand state stamped as the frame, camera info every info_every
    frames, a report line per phase; a stop ends the phase early."""
    pool = {
        "states": [hand_state(100 + k, f=(-10.0 - k, 10.0)) for k in range(3)],
        "datas": [bytes([k]) * 6 for k in range(3)],
        "width": 2,
        "height": 1,
    }
    phases = pacing.plan([1000.0], seconds=0.004, warmup_s=0.002)
    report: list[dict] = []
    got = list(e2e_camera.paced_frames(pool, phases, 3, report))
    assert [img.header.seq for _, _, img in got] == list(range(6))
    assert [img.data[0] for _, _, img in got] == e2e_camera.playback_order(3, 6)
    for info_due, st, img in got:
        assert st.header == img.header and info_due == (img.header.seq % 3 == 0)
        assert st.finger_pos_mm == pool["states"][img.data[0]].finger_pos_mm
    assert [(r["name"], r["sent"]) for r in report] == [("warmup", 2), ("1000fps", 4)]
    stopped: list[dict] = []
    assert list(e2e_camera.paced_frames(pool, phases, 3, stopped, lambda: True)) == []
    assert [r["sent"] for r in stopped] == [0, 0]


def test_a_rate_change_sends_the_next_phase_a_period_after_the_last_frame() -> None:
    """Not two frames at once at a phase change: perception keeps only the newest frame,
    so the last frame of every phase but the last went unanswered. The gap's lower bound
    holds by construction (a sleep never ends early), so this asserts no timing."""
    pool = {"states": [hand_state(100)], "datas": [bytes(6)], "width": 2, "height": 1}
    phases = pacing.plan([20.0, 1000.0], seconds=0.1, warmup_s=0.0)
    stamps = [img.header.stamp_ns for _, _, img in e2e_camera.paced_frames(pool, phases, 0, [])]
    last_slow = phases[0]["count"] - 1
    assert stamps[last_slow + 1] - stamps[last_slow] >= 0.05e9 * 0.99  # 20 fps's period


def test_e2e_bench_breaks_each_answered_frame_into_its_stages() -> None:
    """The real pipeline's nodes trace each frame (BELTGRIP_TRACE_DIR); the bench joins
    the traces of four processes by seq, and the stages of a frame add up to its whole
    path, which is the latency the motor side measured."""
    p = _module(
        "beltgrip.bench.e2e", "--rates", "30", "--seconds", "1", "--warmup", "0.5", "--pool", "4",
        timeout=180,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    doc = json.loads(p.stdout)
    ph = doc["phases"]["30fps"]
    # the in-process floor, hot and paced at the camera's rate, over the same frames
    fl = doc["floor_in_process"]["30fps"]
    assert fl["with_codec"]["n"] == fl["paced_with_codec"]["n"] == fl["frames"] == 30
    st = ph["stages"]
    assert st["frames"] > 0 and st["frames"] + st["incomplete"] == ph["published"]
    assert list(st["stages"]) == [name for name, _, _ in stages.STAGES]
    total = sum(v["mean_ms"] for v in st["stages"].values())
    assert abs(total - st["whole_path"]["mean_ms"]) < 0.001 * len(st["stages"])
    if st["incomplete"] == 0:
        assert abs(st["whole_path"]["mean_ms"] - ph["frame_to_command"]["mean_ms"]) < 0.002


def test_hil_bench_names_an_unknown_object_before_launching_anything() -> None:
    p = _module("beltgrip.bench.hil", "--object", "warp_drive", timeout=60)
    assert p.returncode == 2 and "--object: unknown sample 'warp_drive'" in p.stderr
    assert p.stdout == ""


def test_hil_bench_runs_the_shipped_pipeline_and_sums_its_runs() -> None:
    """`python -m beltgrip.bench.hil --runs 2`: pipelines/hil.toml as shipped (hil_sim,
    the real motor bridge over a pty to the emulator, perception, controller, recorder)
    launched twice, each run's verdict and latencies read off the bus, and the summary
    the hil section's target is judged on built from those runs. The small circle (about
    12 s a run) rather than the bench's square: the path, not the goal, is under test."""
    # each run ends by the trial's end, or its 60 s of wall time (and the launcher's stop);
    # the whole inside pytest's own 300 s, which would leave the launched nodes behind
    p = _module(
        "beltgrip.bench.hil", "--object", "circle", "--size", "small", "--runs", "2",
        "--timeout-s", "60", timeout=280,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    doc = json.loads(p.stdout)
    runs, summary = doc["runs"], doc["summary"]
    assert len(runs) == summary["runs"] == 2
    assert [r["outcome"] for r in runs] == summary["outcomes"]
    assert summary["successes"] == sum(r["outcome"] == "success" for r in runs) >= 1
    for r in runs:
        assert r["launch_rc"] == 0 and r["recorder"] is True, r
        assert r["bridge"]["commands_received"] > 0 and r["bridge"]["commands_rejected"] == 0
        lat, split = r["command_latency_ms"], r["command_latency_split_ms"]
        assert lat["n"] > 0 and 0 < lat["p50"] <= lat["p95"], lat
        assert 0 < split["loop"]["n"] <= lat["n"]
    p95 = [r["command_latency_ms"]["p95"] for r in runs]
    assert summary["latency_p95_ms_range"] == [min(p95), max(p95)]
    period = summary["period_ms"]
    assert summary["runs_with_p95_within_a_period"] == sum(x <= period for x in p95)
    for r in runs:  # hil_sim's own frame count leaves frame 0 out
        w = r["world"]
        assert w["frames_published"] == r["frames"] + 1 and w["real_time_factor"] > 0, (w, r)
        assert w["kept_real_time"] is (r["late_frames"] == 0 and r["slips"] == 0), (w, r)
    kept = [r for r in runs if r["world"]["kept_real_time"]]
    assert summary["runs_world_kept_real_time"] == len(kept)
    assert summary["runs_world_kept_real_time_with_p95_within_a_period"] == sum(
        r["command_latency_ms"]["p95"] <= period for r in kept
    )
    assert len(re.findall(r"^hil run [12]/2: ", p.stderr, re.M)) == 2
    target = report.versus_hil(summary)
    assert None not in target["value"].values(), target
    assert target["met"] is (
        summary["successes"] >= report.TARGET_HIL_SUCCESS_SHARE * 2
        and summary["runs_with_p95_within_a_period"] == 2
    )


def test_bench_measures_the_bus_alone_through_the_cli() -> None:
    """`beltgrip bench --only bus_floor`: the e2e graph's three hops in raw Zenoh (five
    processes on loopback), every frame of each rate accounted for, and a table row per
    rate."""
    p = _bench("--only", "bus_floor", "--scale", "0.05")
    assert p.returncode == 0, p.stderr[-3000:]
    sec = json.loads(p.stdout)["sections"]["bus_floor"]
    assert sec["ok"], sec
    phases = sec["result"]["phases"]
    assert list(phases) == ["30fps", "60fps", "90fps"]
    for name, ph in phases.items():
        f = ph["frame_to_reply"]
        assert ph["published"] == round(ph["rate_hz"] * 1.0), name
        assert f["n"] + ph["unanswered"] == ph["published"] and f["n"] > 0, name
        assert 0 < f["p50_ms"] <= f["p99_ms"] <= f["max_ms"], name
        assert re.search(rf"bus alone {name} ms p50 / p99 / max, lost\s+{f['p50_ms']} /", p.stderr)


def test_bench_closed_loop_reports_the_physics_cost_of_each_frame() -> None:
    """`beltgrip bench --only closed_loop`: beside the trial's outcome, the simulator's
    own CPU per frame, what a real-time world must fit in a period, in JSON and table."""
    p = _bench("--only", "closed_loop", "--scale", "0.05")
    assert p.returncode == 0, p.stderr[-3000:]
    (tr,) = json.loads(p.stdout)["sections"]["closed_loop"]["result"]
    ph = tr["physics_cpu_ms"]
    assert 0 < ph["p50"] <= ph["p95"] <= ph["max"]
    assert 0 <= ph["frames_over_a_period"] <= tr["frames"]
    assert re.search(
        rf"its physics, CPU ms a frame p50 / p95 / max\s+{ph['p50']} / {ph['p95']} /", p.stderr
    )


def test_bus_floor_names_a_child_that_died() -> None:
    """A relay or the router that exits mid-run fails the section by name, rather than
    reporting every frame unanswered as a figure."""
    dead = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    dead.wait(timeout=30)
    with pytest.raises(RuntimeError, match=r"the perception process exited \(3\)"):
        bus_floor._check_alive({"perception": dead})


def test_bench_targets_put_the_bus_alone_beside_the_floor_target() -> None:
    """The bus alone is shown beside the e2e target's figures and changes nothing of
    whether the target is met; without the section the value has no such keys."""
    f = {"n": 10, "p50_ms": 2.0, "p99_ms": 3.0, "max_ms": 4.0, "mean_ms": 2.0}
    floor = {"n": 10, "p50_ms": 1.5, "p99_ms": 2.0, "max_ms": 2.0, "mean_ms": 1.5}
    e2e = {
        "phases": {"90fps": {"frame_to_command": f, "lost_at_controller": 0}},
        "floor_in_process": {"90fps": {"with_codec": floor, "paced_with_codec": floor}},
        "lost_at_recorder": 0,
    }
    bus = {"phases": {"90fps": {"frame_to_reply": {**f, "p50_ms": 0.9, "p99_ms": 1.4}}}}
    name = "e2e_90fps_within_floor+1ms_p50_2x_p99_0_lost"
    alone = report.targets({"e2e": {"ok": True, "result": e2e}})[name]
    both = report.targets(
        {"e2e": {"ok": True, "result": e2e}, "bus_floor": {"ok": True, "result": bus}}
    )[name]
    assert alone["met"] is both["met"] is True
    assert "bus_alone_p50_ms" not in alone["value"]
    assert both["value"] == {**alone["value"], "bus_alone_p50_ms": 0.9, "bus_alone_p99_ms": 1.4}


def test_bench_hil_target_needs_nine_turns_in_ten_and_every_p95_within_a_frame() -> None:
    """The optional hil section's verdict: 9 of 10 turned and each run's p95 within a
    frame period; the loop's own share is shown beside it and decides nothing; not run,
    not measured (never a pass). Its table row names both."""

    def verdict(successes: int, within: int, loop_within: int = 10) -> dict:
        summary = {
            "runs": 10,
            "successes": successes,
            "latency_p95_ms_range": [20.0, 60.0],
            "runs_with_p95_within_a_period": within,
            "loop_p95_ms_range": [11.8, 15.2],
            "runs_with_loop_p95_within_a_period": loop_within,
            "runs_with_slips": 3,
            "machine_probe": {"held_physics_cpu_ms": 12.2},
        }
        sections = {"hil": {"ok": True, "result": {"summary": summary, "runs": []}}}
        return report.targets(sections)[report.HIL_TARGET], sections

    assert verdict(9, 10)[0]["met"] is True
    assert verdict(8, 10)[0]["met"] is False
    assert verdict(10, 9)[0]["met"] is False
    assert verdict(10, 9, loop_within=10)[0]["value"]["runs_with_loop_p95_within_a_period"] == 10
    assert verdict(10, 10, loop_within=0)[0]["met"] is True
    assert report.targets({})[report.HIL_TARGET] == {"value": None, "met": None}
    _, sections = verdict(10, 0)
    rows = report.table_rows({"sections": sections, "targets": report.targets(sections)})
    assert ("hil 10 runs: turned, p95 ms, within a frame", "10, [20.0, 60.0], 0") == rows[0][:2]
    assert "the loop's own share: p95 [11.8, 15.2], within a frame in 10" in rows[0][2]
    assert "world" not in rows[0][2]  # a summary from before the runs' world timing
    _, sections = verdict(10, 0)
    summary = sections["hil"]["result"]["summary"]
    kept = "runs_world_kept_real_time"
    summary |= {kept: 7, f"{kept}_with_p95_within_a_period": 6}
    rows = report.table_rows({"sections": sections, "targets": report.targets(sections)})
    assert "the world kept real time in 7 (p95 within a frame in 6 of those); probe" in rows[0][2]
    assert not suite.SECTIONS["hil"].default  # ten real-time runs: only when named


def test_hil_bench_splits_a_late_command_into_the_frame_and_the_loop() -> None:
    """Each command's latency is its frame's lateness on the bus plus the loop's share,
    paired by seq and stamp; a command whose frame was not seen (or is another trial's
    frame of the same seq) is in neither part."""
    ms = 1_000_000
    frames = {k: (100 * k * ms, (100 * k + lag) * ms) for k, lag in enumerate((50, 5, 8, 4, 6))}
    frames[5] = (500 * ms, 504 * ms)
    commands = [  # (seq, stamp, receipt): the loop's share is receipt - the truth's
        (k, 100 * k * ms, frames[k][1] + loop * ms) for k, loop in enumerate((10, 12, 3, 7, 9))
    ]
    commands += [
        (5, 999 * ms, 1000 * ms),  # another frame's stamp: left out
        (6, 600 * ms, 700 * ms),  # no truth seen: left out
    ]
    split = hil.latency_split(commands, frames)
    # nearest rank over five: p50 the 3rd smallest, p95 the 5th
    assert split["frame_on_bus"] == {"n": 5, "p50": 6.0, "p95": 50.0}
    assert split["loop"] == {"n": 5, "p50": 9.0, "p95": 12.0}
    assert hil.latency_split([], frames)["loop"] == {"n": 0, "p50": None, "p95": None}


def test_perception_bench_times_the_search_window_it_tracked() -> None:
    """The segmentation of each frame's search window is timed beside the whole step: the
    windows are the ones the step used (the workspace first, then the tracked box), so the
    window is a part of the frame and every frame finds the object."""
    p = _module("beltgrip.bench.perception", "--frames", "12")
    assert p.returncode == 0, p.stderr[-2000:]
    doc = json.loads(p.stdout)
    assert doc["found"] == 12
    # the workspace alone is half the frame (the hand file's belts and finger span): a
    # median well below that is the tracked box
    assert 0 < doc["window_area_of_frame_p50"] < 0.4
    assert doc["window_segmentation"]["p50_ms"] > 0
    rows = report.table_rows(
        {"sections": {"perception": {"ok": True, "result": doc}}, "targets": {}}
    )
    assert any(r[0] == "  of which segmenting the window, p50" for r in rows)


def test_faults_bench_runs_the_latency_alone_and_names_a_bad_value() -> None:
    """python -m beltgrip.bench.faults --latency-only: the faulty trial has the command
    latency and nothing else (no dropped frames, the file's noise); a negative latency is
    refused by name."""

    def faults(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "beltgrip.bench.faults", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=180)

    out = faults("--objects", "circle", "--sizes", "small", "--goal-deg", "15", "--workers", "1",
                 "--latency-only", "--latency-ms", "20", "--jitter-ms", "0")  # fmt: skip
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert (d["drop_prob"], d["noise_factor"], d["latency_ms"]) == (0.0, 1.0, "20 +- 0")
    assert d["clean"]["trials"] == d["faults"]["trials"] == 1
    bad = faults("--latency-ms", "-1")
    assert bad.returncode == 2 and "--latency-ms" in bad.stderr

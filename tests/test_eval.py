"""The experiment: eval is resumable, eval and demo write their outputs, compare reports.

That a trial in-process and over the bus agree is tests/test_lockstep.py's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from beltgrip.eval.experiment import grid, load_done, run_grid

GOAL = 15.0  # a short rotation keeps the test quick; the mechanics are those of 360


def _beltgrip(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", *args],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


def test_eval_is_resumable(tmp_path: Path) -> None:
    specs = grid(["B"], ["circle"], ["small"], 2, base_seed=1)
    first = run_grid(specs[:1], tmp_path, "sim.toml", goal_deg=GOAL)
    assert len(load_done(tmp_path / "trials.jsonl")) == 1
    both = run_grid(specs, tmp_path, "sim.toml", goal_deg=GOAL)
    assert both[0] == first[0]  # the finished trial was not run again
    assert len((tmp_path / "trials.jsonl").read_text().splitlines()) == 2


def test_eval_command_writes_tables(tmp_path: Path) -> None:
    out = tmp_path / "ev"
    r = _beltgrip(
        "eval",
        "--methods",
        "A",
        "--objects",
        "circle",
        "--sizes",
        "large",
        "--quick",
        "--goal-deg",
        str(GOAL),
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "results.json").read_text())
    assert res["summary"]["trials"] == 1 and len(res["trials"]) == 1
    t5 = (out / "table5.md").read_text()
    rows = [
        [c.strip() for c in line.strip("|").split("|")]
        for line in t5.splitlines()
        if line.startswith("| ")
    ]
    head, success = rows[0], next(r for r in rows if r[:2] == ["Success", "large"])
    assert head == ["Case", "Size", "A (ours)", "A (paper)"]
    ours = 100.0 * (res["trials"][0]["outcome"] == "success")
    # our rate beside the paper's Table 5 figure for Method A, large samples
    assert success[2:] == [f"{ours:.1f}", "50.0"]
    assert "| circle | large |" in (out / "table6.md").read_text()
    assert (out / "rates.png").stat().st_size > 0


def test_demo_writes_its_outputs(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    r = _beltgrip(
        "demo", "--object", "circle", "--method", "A", "--goal-deg", str(GOAL), "--out", str(out)
    )
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["object"] == "circle" and summary["method"] == "A"
    assert summary["outcome"] in ("success", "drop", "stall", "timeout")
    for name in ("recording.mcap", "plot.png", "camera.mp4", "nodes.log"):
        assert (out / name).stat().st_size > 0, name


def test_demo_realtime_paces_the_simulator_and_no_video_skips_the_video(tmp_path: Path) -> None:
    """`beltgrip demo --realtime --no-video`: the run's pipeline has the simulator on the
    wall clock (the lock-step default otherwise), the summary says so, and no camera.mp4
    is written while the recording, plot and log are."""
    out = tmp_path / "rt"
    r = _beltgrip(
        "demo", "--realtime", "--no-video", "--object", "circle", "--size", "small",
        "--goal-deg", str(GOAL), "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "circle (small), method proposed, real time" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["clock"] == "realtime" and "video" not in summary
    assert summary["outcome"] in ("success", "drop", "stall", "timeout") and summary["frames"] > 0
    nodes = json.loads((out / "pipeline.json").read_text())["nodes"]
    (sim,) = (n for n in nodes.values() if n["type"] == "sim")
    assert sim["params"]["clock"] == "realtime"
    assert not (out / "camera.mp4").exists()
    for name in ("recording.mcap", "plot.png", "nodes.log"):
        assert (out / name).stat().st_size > 0, name
    # whether the world kept real time (either may happen on a loaded machine), said once
    # by the node in its log, by the demo, in the summary and by `beltgrip info`
    world = summary["simulated_world"]["sim"]
    # from the last status recorded: node.status may drop, so up to a heartbeat older than
    # the node's own last words; frame 0 counts
    assert 0 < world["frames_published"] <= summary["frames"] + 1, world
    assert world["real_time_factor"] > 0 and isinstance(world["kept_real_time"], bool)
    said = "the simulated world " + ("kept" if world["kept_real_time"] else "fell behind")
    assert f"world: {said}" in r.stdout, r.stdout
    r_info = _beltgrip("info", str(out / "recording.mcap"), timeout=60)
    assert f"world:     sim: {said}" in r_info.stdout, r_info.stdout
    assert "[sim] the simulated world " in (out / "nodes.log").read_text()
    lockstep = tmp_path / "ls"
    r = _beltgrip(
        "demo", "--no-video", "--object", "circle", "--size", "small", "--goal-deg", str(GOAL),
        "--out", str(lockstep),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    ls_summary = json.loads((lockstep / "summary.json").read_text())
    assert ls_summary["clock"] == "lockstep" and ls_summary["simulated_world"] == {}
    assert "world:" not in r.stdout
    nodes = json.loads((lockstep / "pipeline.json").read_text())["nodes"]
    assert {n["params"].get("clock") for n in nodes.values() if n["type"] == "sim"} == {"lockstep"}


def test_demo_bad_object_is_a_clear_error(tmp_path: Path) -> None:
    r = _beltgrip("demo", "--object", "dodecahedron", "--out", str(tmp_path), timeout=60)
    assert r.returncode == 2 and "dodecahedron" in r.stderr


def _rec(method: str, obj: str, trial: int, outcome: str, angle: float) -> dict:
    return {
        "method": method, "object": obj, "size": "large", "trial": trial, "seed": 1,
        "outcome": outcome, "final_angle_deg": angle, "max_angle_deg": angle,
        "duration_s": 1.0, "frames": int(angle), "loop_fps": 100.0, "detail": "",
    }  # fmt: skip


def test_eval_compare_reports_what_a_change_changed(tmp_path: Path) -> None:
    """Two runs compared on the trials they share; a finished run (results.json) against
    one still running (trials.jsonl); a folder without results is exit 2, named."""
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    ra = [
        _rec("A", "square", 0, "success", 359.2),
        _rec("A", "square", 1, "drop", 120.0),
        _rec("B", "circle", 0, "success", 359.5),
    ]
    rb = [
        _rec("A", "square", 0, "success", 359.2),  # identical
        _rec("A", "square", 1, "success", 359.1),  # changed outcome
        _rec("B", "star", 0, "stall", 50.0),  # only in b
    ]
    (a / "results.json").write_text(json.dumps({"summary": {}, "trials": ra}))
    (b / "trials.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rb))
    r = _beltgrip("eval", "--compare", str(a), str(b))
    assert r.returncode == 0, r.stderr
    assert "2 common trials (1 only in" in r.stdout
    assert "1 with the same outcome, 1 identical" in r.stdout
    assert "| Success, A | 50.0 | 100.0 |" in r.stdout
    assert "- A/square/large/1: drop 120.0 -> success 359.1" in r.stdout
    r = _beltgrip("eval", "--compare", str(a), str(tmp_path / "missing"))
    assert r.returncode == 2 and "missing: no results.json or trials.jsonl" in r.stderr


def test_table6_classes_and_the_agreement_with_the_paper() -> None:
    """Issue 17's per-sample comparison: turned (mean >= 355, sd < 5), partial (mean >=
    180) or stopped, ours against the paper's Table 6 on the samples both have."""
    from beltgrip.eval.report import table6_agreement, table6_agreement_md, table6_class

    assert table6_class(359.2, 0.4) == "turned"
    assert table6_class(359.2, 5.0) == "partial"  # every revolution, but not every trial
    assert table6_class(293.8, 110.8) == "partial"
    assert table6_class(179.9, 0.0) == "stopped"

    def rec(method: str, obj: str, angle: float, trial: int) -> dict:
        outcome = "success" if angle > 359 else "stall"
        return {
            "method": method, "object": obj, "size": "large", "trial": trial,
            "outcome": outcome, "final_angle_deg": angle,
        }  # fmt: skip

    records = [rec("proposed", "rectangle", 359.0 + 0.1 * t, t) for t in range(3)]  # paper: turned
    records += [rec("A", "rectangle", 92.0, t) for t in range(3)]  # paper 91.5: stopped
    records += [rec("proposed", "trapezoid", a, t) for t, a in enumerate((93.0, 94.0, 92.0))]
    agree = table6_agreement(records)
    assert agree["proposed"]["same"] == 1 and agree["proposed"]["samples"] == 2
    assert agree["proposed"]["differ"] == ["trapezoid/large: stopped (paper turned)"]
    assert agree["A"] == {"same": 1, "samples": 1, "differ": []}
    assert "B" not in agree
    assert "| proposed | 1 of 2 |" in table6_agreement_md(records)


def test_an_errored_trial_is_in_no_figure() -> None:
    """An errored trial (here as an older beltgrip wrote it, with 0.0 for its angles) is
    in no rate, mean or total, and listed with its message: before, it was a 0.0 in
    Table 6 and a failure in every rate."""
    from beltgrip.eval.report import compare, compare_md, rates, table5_md, table6_md

    ran = _rec("A", "square", 0, "success", 359.2)
    err = {**_rec("A", "square", 1, "error", 0.0), "detail": "RuntimeError: sim exit 1\ntail"}
    only_err = {**_rec("A", "star", 0, "error", 0.0), "detail": "ConfigError: bad"}
    recs = [ran, err, only_err]
    assert rates(recs)["success"]["large"]["A"] == 100.0  # of the one trial that ran
    t6 = table6_md(recs)
    assert "| square | large | 359.2 ± 0.0 (1 errored) |" in t6  # not bold: not all reached
    assert "| star | large | errored |" in t6 and "0.0 ±" not in t6
    assert "| Total | large | 359.2 |" in t6
    t5 = table5_md(recs)
    assert "3 trials: 1 ran, 2 errored" in t5
    assert "- A/square/large/1: RuntimeError: sim exit 1\n" in t5
    assert "- A/star/large/0: ConfigError: bad" in t5
    c = compare_md(compare([ran, err], [ran, {**err, "outcome": "drop"}]), "a", "b")
    assert "- A/square/large/1: error -> drop 0.0" in c and "1 in a, 0 in b" in c


def test_demo_without_a_usable_recording_says_so_instead_of_crashing(tmp_path: Path) -> None:
    """The demo's plot, video and summary come from the run's recording. A pipeline with
    no recorder is refused before anything runs (exit 2); a recording with nothing in it
    (here, a recorder that records no topic) ends the demo with the trial's outcome and
    the reason, exit 1, and no summary (before: a RecordingError traceback after the
    whole run, in both)."""
    from beltgrip.pipeline import PIPELINES_DIR

    text = (PIPELINES_DIR / "sim.toml").read_text()
    text = text.replace('hand = "hand.toml"', f'hand = "{PIPELINES_DIR / "hand.toml"}"')
    cut = text.index("[nodes.recorder]")
    no_recorder = tmp_path / "no_recorder.toml"
    no_recorder.write_text(text[:cut])
    r = _beltgrip("demo", "--pipeline", str(no_recorder), "--out", str(tmp_path / "a"))
    assert r.returncode == 2, r.stderr[-2000:]
    assert "needs exactly one 'recorder' node, has 0: the demo's plot" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "a" / "recording.mcap").exists()

    empty = tmp_path / "empty.toml"
    section = "[nodes.recorder.params]"
    empty.write_text(text.replace(section, section + '\ninclude = ["none"]'))
    out = tmp_path / "b"
    r = _beltgrip(
        "demo", "--pipeline", str(empty), "--no-video", "--object", "circle", "--size", "small",
        "--goal-deg", str(GOAL), "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 1, r.stderr[-2000:]
    assert "but the recording cannot be read" in r.stderr and "no readable messages" in r.stderr
    assert "could not write plot.png" in r.stderr and "Traceback" not in r.stderr
    assert not (out / "summary.json").exists()

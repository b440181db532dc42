"""Custom outlines (--shapes-file) through the command line, as a user runs them: demo,
eval and eval --bus rotate them; an errored trial is no result anywhere (issue 19, 1).

Short trials (a 15 deg goal): what is tested is that the paths run and report, not the
rotation, which tests/test_sim_objects.py and the closed-loop tests cover."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

GOAL = "15"
BLOB = {"name": "blob", "outline_mm": [[-12, -12], [12, -12], [12, 12], [-12, 12]]}
# a second outline, for the trial the errored-trial test makes fail
KITE = {"name": "kite", "outline_mm": [[0, -14], [10, 0], [0, 14], [-10, 0]]}
OUTCOMES = ("success", "drop", "stall", "timeout")


def _shapes(tmp_path: Path, *objects: dict) -> Path:
    path = tmp_path / "shapes.json"
    path.write_text(json.dumps({"objects": list(objects)}))
    return path


def _beltgrip(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", *args],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


def test_demo_rotates_a_custom_outline(tmp_path: Path) -> None:
    """Before: `nodes.sim.params: Invalid enum value 'custom'` and exit 2, always. Also:
    the post-processing steps are named with their time (they take minutes on a long
    run, after the live line has stopped)."""
    out = tmp_path / "demo"
    shapes = _shapes(tmp_path, BLOB)
    r = _beltgrip("demo", "--shapes-file", str(shapes), "--object", "blob",
                  "--goal-deg", GOAL, "--no-video", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["object"], summary["size"]) == ("blob", "custom")
    assert summary["outcome"] in OUTCOMES and summary["frames"] > 0
    assert "wrote plot.png in" in r.stderr


@pytest.mark.parametrize("bus", [False, True], ids=["in-process", "bus"])
def test_eval_runs_custom_outlines(bus: bool, tmp_path: Path) -> None:
    """Before: every trial errored in-process (and was still tabled as `0.0 ± 0.0`), a
    traceback with --bus."""
    out = tmp_path / "ev"
    shapes = _shapes(tmp_path, BLOB)
    r = _beltgrip("eval", "--shapes-file", str(shapes), "--methods", "A", "--quick",
                  "--goal-deg", GOAL, "--out", str(out), *(["--bus"] if bus else []))  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    (trial,) = json.loads((out / "results.json").read_text())["trials"]
    assert (trial["object"], trial["size"]) == ("blob", "custom")
    assert trial["outcome"] in OUTCOMES and trial["frames"] > 0
    t6 = (out / "table6.md").read_text()
    assert f"| blob | custom | {'**' * (trial['outcome'] == 'success')}" in t6
    assert f"{trial['final_angle_deg']:.1f} ± 0.0" in t6  # the angle measured, not 0.0
    assert "errored" not in t6.lower()


# Runs `beltgrip eval` in a process whose in-process trial raises for the object "kite":
# the one way to make a trial error on purpose, everything else being the real CLI.
FAILING_EVAL = """
import sys
import beltgrip.eval.worker as ex
from beltgrip import cli
real = ex.run_in_process
def run(p, spec, *a, **k):
    if spec.object == "kite":
        raise RuntimeError("injected: the kite's pipeline failed")
    return real(p, spec, *a, **k)
ex.run_in_process = run
sys.exit(cli.main(sys.argv[1:]))
"""


def test_an_errored_trial_is_no_result_and_is_run_again(tmp_path: Path) -> None:
    """One of two trials errors: exit 1, the error listed with its message (stderr, both
    tables, results.json), and in no rate or angle (the rates are of the one trial that
    ran, the kite's cell reads "errored", not 0.0). A rerun into the same --out runs the
    errored trial again, and then every trial has a result: exit 0."""
    out = tmp_path / "ev"
    shapes = _shapes(tmp_path, BLOB, KITE)
    args = ["eval", "--shapes-file", str(shapes), "--methods", "A", "--quick",
            "--goal-deg", GOAL, "--out", str(out)]  # fmt: skip
    r = subprocess.run([sys.executable, "-c", FAILING_EVAL, *args],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 1, r.stderr
    message = "A/kite/custom/0: RuntimeError: injected: the kite's pipeline failed"
    assert message in r.stderr and "1 of 2 trial(s) errored" in r.stderr
    t5, t6 = (out / "table5.md").read_text(), (out / "table6.md").read_text()
    for table in (t5, t6):
        assert "Errored trials (1)" in table and f"- {message}" in table
        assert "2 trials: 1 ran, 1 errored" in table
    assert "| kite | custom | errored |" in t6
    summary = json.loads((out / "results.json").read_text())["summary"]
    blob = json.loads((out / "trials.jsonl").read_text().splitlines()[0])
    assert blob["object"] == "blob"
    ran_rate = {c: 100.0 * (blob["outcome"] == c) for c in ("success", "stall", "drop")}
    for case, pct in ran_rate.items():  # of the one trial that ran, not of two
        assert summary["rates"][case]["custom"]["A"] == pct
    assert summary["ran"] == 1 and [e["trial"] for e in summary["errored"]] == ["A/kite/custom/0"]
    assert list(summary["angles"]) == ["blob/custom"]
    kite = json.loads((out / "trials.jsonl").read_text().splitlines()[1])
    assert kite["outcome"] == "error" and kite["final_angle_deg"] is None

    again = _beltgrip(*args)
    assert again.returncode == 0, again.stderr
    trials = json.loads((out / "results.json").read_text())["trials"]
    assert [t["object"] for t in trials] == ["blob", "kite"]
    assert all(t["outcome"] in OUTCOMES for t in trials)
    assert "errored" not in (out / "table6.md").read_text().lower()


def test_custom_size_needs_a_shapes_file(tmp_path: Path) -> None:
    """size "custom" names no sample: a pipeline with it and no shapes file is refused
    where it is read (exit 2, the field named), not deep inside the simulator."""
    from beltgrip.pipeline import PIPELINES_DIR

    text = (PIPELINES_DIR / "sim.toml").read_text()
    text = text.replace('size = "large"', 'size = "custom"')
    text = text.replace('hand = "hand.toml"', f'hand = "{PIPELINES_DIR / "hand.toml"}"')
    assert 'size = "custom"' in text
    pipeline = tmp_path / "custom.toml"
    pipeline.write_text(text)
    r = _beltgrip("eval", "--pipeline", str(pipeline), "--quick", "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert 'size "custom" needs a shapes_file' in r.stderr and "custom.toml" in r.stderr


def test_demo_rerun_leaves_no_stale_output(tmp_path: Path) -> None:
    """Before: a rerun with --no-video into a used --out left the old camera.mp4 (and a
    failed rerun the old summary.json), read as this run's. Now each output the run
    does not write is gone, and each it writes is new."""
    out = tmp_path / "demo"
    out.mkdir()
    for name in ("camera.mp4", "summary.json", "plot.png"):
        (out / name).write_text("from an earlier run")
    (out / "mine.txt").write_text("the user's own file")
    r = _beltgrip("demo", "--object", "circle", "--method", "A", "--goal-deg", GOAL,
                  "--no-video", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert not (out / "camera.mp4").exists()
    assert json.loads((out / "summary.json").read_text())["object"] == "circle"
    assert (out / "plot.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "mine.txt").exists()  # only the demo's own outputs are removed

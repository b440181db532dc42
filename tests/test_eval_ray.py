"""`beltgrip eval --ray local`: the trials as tasks of a Ray cluster on this machine (2
CPUs, loopback), through the CLI, against the same grid in local processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray", reason="the cluster extra: pip install 'beltgrip[cluster]'")

GRID = ["--methods", "proposed", "--objects", "square,rectangle", "--sizes", "large"]
# loop_fps is the trial's frames over its wall time: a measurement of the machine, not a
# result of the trial, so it is the one field that differs between two runs of a trial
MEASURED = {"loop_fps"}


def _eval(out: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", "eval", *GRID, "--out", str(out), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _lines(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "trials.jsonl").read_text().splitlines()]


def _by_trial(out: Path) -> dict[tuple, dict]:
    recs = {}
    for r in _lines(out):
        recs[(r["method"], r["object"], r["size"], r["trial"])] = {
            k: v for k, v in r.items() if k not in MEASURED
        }
    return recs


def test_a_ray_run_equals_a_jobs_run_trial_by_trial(tmp_path: Path) -> None:
    ray_out, jobs_out = tmp_path / "ray", tmp_path / "jobs"
    args = ["--trials", "2", "--goal-deg", "20"]
    p = _eval(ray_out, *args, "--ray", "local")
    assert p.returncode == 0, p.stderr[-3000:]
    q = _eval(jobs_out, *args, "--jobs", "2")
    assert q.returncode == 0, q.stderr[-3000:]
    got, want = _by_trial(ray_out), _by_trial(jobs_out)
    assert len(got) == 4 and got == want
    assert all(r["outcome"] != "error" for r in got.values())
    # the same results file and reports
    assert json.loads((ray_out / "settings.json").read_text()) == json.loads(
        (jobs_out / "settings.json").read_text()
    )
    assert (ray_out / "table5.md").read_text() == (jobs_out / "table5.md").read_text()


def _running_trial_tasks() -> list[int]:
    """pids of Ray workers executing a trial now (Ray titles them ray::<function>)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes()
        except OSError:
            continue
        if cmd.startswith(b"ray::_trial_task"):
            pids.append(int(d.name))
    return pids


def test_a_worker_killed_mid_run_loses_no_trial_and_counts_none_twice(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "beltgrip.cli", "eval", *GRID, "--trials", "3"]
        + ["--goal-deg", "45", "--ray", "local", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    killed = None
    try:
        deadline = time.monotonic() + 120
        while killed is None and time.monotonic() < deadline and proc.poll() is None:
            running = _running_trial_tasks()
            if running:
                os.kill(running[0], signal.SIGKILL)
                killed = running[0]
            time.sleep(0.05)
        log, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert killed is not None, "no trial task was seen running: nothing was tested\n" + log
    assert proc.returncode == 0, log[-3000:]
    lines = _lines(out)
    keys = [(r["object"], r["trial"]) for r in lines]
    assert sorted(keys) == sorted((o, t) for o in ("square", "rectangle") for t in range(3))
    assert all(r["outcome"] != "error" for r in lines), lines


def test_a_rerun_on_ray_runs_only_what_is_missing(tmp_path: Path) -> None:
    out = tmp_path / "resume"
    args = ["--trials", "2", "--goal-deg", "20", "--ray", "local"]
    p = _eval(out, *args)
    assert p.returncode == 0, p.stderr[-3000:]
    first = _by_trial(out)
    # an interrupted run: the last trial's line never written
    lines = (out / "trials.jsonl").read_text().splitlines()
    (out / "trials.jsonl").write_text("\n".join(lines[:-1]) + "\n")
    missing = json.loads(lines[-1])
    p = _eval(out, *args)
    assert p.returncode == 0, p.stderr[-3000:]
    again = _lines(out)
    assert len(again) == len(lines)  # one trial run, none twice
    assert {k: v for k, v in again[-1].items() if k not in MEASURED} == {
        k: v for k, v in missing.items() if k not in MEASURED
    }
    assert _by_trial(out) == first
    # and a rerun with nothing missing starts no trial
    p = _eval(out, *args)
    assert p.returncode == 0 and len(_lines(out)) == len(lines), p.stderr[-3000:]


def test_ray_and_bus_together_are_refused_and_a_bad_address_is_named(tmp_path: Path) -> None:
    p = _eval(tmp_path / "x", "--quick", "--ray", "local", "--bus")
    assert p.returncode == 2 and "not with --bus" in p.stderr
    p = _eval(tmp_path / "y", "--quick", "--ray", "ray://127.0.0.1:1", timeout=120)
    assert p.returncode == 2 and "--ray ray://127.0.0.1:1: cannot join the cluster" in p.stderr

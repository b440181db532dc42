"""`beltgrip launch`: real processes, a real Zenoh router on a loopback port."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

from helpers import launch, write_pipeline


def _collect(proc: subprocess.Popen[str]) -> tuple[list[str], threading.Thread]:
    lines: list[str] = []

    def read() -> None:
        for line in proc.stdout:  # type: ignore[union-attr]
            lines.append(line.rstrip())

    t = threading.Thread(target=read, daemon=True)
    t.start()
    return lines, t


def _pids(lines: list[str]) -> dict[str, int]:
    out = {}
    for line in lines:
        if mt := re.search(r"started (\S+) \(\S+, pid (\d+)\)", line):
            out[mt.group(1)] = int(mt.group(2))
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie not yet reaped still answers kill(0): look at its state
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_thousand_full_frames_between_two_processes_lose_nothing(tmp_path: Path) -> None:
    n = 1000
    pipeline, _ = write_pipeline(
        tmp_path,
        {
            "probe": {"type": "probe", "params": {"expect": n, "report": "probe.json"}},
            "cam": {"type": "test_pattern", "params": {"count": n, "width": 848, "height": 480}},
        },
    )
    proc = launch(pipeline)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    report = json.loads((tmp_path / "probe.json").read_text())
    assert report["received"] == n, out
    assert (report["first_seq"], report["last_seq"]) == (0, n - 1)
    assert report["gaps"] == 0 and report["missing"] == 0 and report["rejected"] == 0


def test_a_killed_node_is_reported(tmp_path: Path) -> None:
    pipeline, _ = write_pipeline(tmp_path, {"probe": {"type": "probe"}})
    proc = launch(pipeline)
    lines, reader = _collect(proc)
    try:
        from helpers import wait_until

        assert wait_until(lambda: "probe" in _pids(lines), 20), lines
        os.kill(_pids(lines)["probe"], signal.SIGKILL)
        assert wait_until(lambda: any("node probe exited with code -9" in x for x in lines), 10)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=10)
        reader.join(2)
    assert proc.returncode == 1  # a node failed: scripts can rely on the status


def test_ctrl_c_stops_every_node_within_5_s(tmp_path: Path) -> None:
    pipeline, _ = write_pipeline(
        tmp_path,
        {
            "probe": {"type": "probe"},
            "cam": {"type": "test_pattern", "params": {"count": 100000, "rate_hz": 30}},
        },
    )
    # as a shell runs it: a job in its own process group, to which the terminal's Ctrl-C
    # goes as a whole
    proc = launch(pipeline, process_group=0)
    lines, reader = _collect(proc)
    from helpers import stop_launch, wait_until

    try:
        assert wait_until(lambda: len(_pids(lines)) == 3, 20), lines
        pids = _pids(lines)
        where = {name: (os.getpgid(pid), os.getsid(pid)) for name, pid in pids.items()}
        session = os.getsid(proc.pid)
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=5)
    finally:
        if proc.poll() is None:  # a failed step above must not leave the pipeline running
            stop_launch(proc, lines, timeout_s=10)
        reader.join(2)
    assert not [n for n, p in pids.items() if _alive(p)], lines
    assert proc.returncode == 0, lines
    # sources stop before the router
    order = [x for x in lines if "SIGINT: stopping" in x]
    assert order and "router" in order[-1], lines
    # each node out of the job's group (the launcher stops them in rank order, above) but
    # in its session: Linux shares CPU time out per session first (autogroups), so a node
    # in a session of its own would make a background node's idle class meaningless
    # (beltgrip/launch.py)
    assert where == {name: (pid, session) for name, pid in pids.items()}, where


def test_bad_pipeline_file_names_the_field(tmp_path: Path) -> None:
    pipeline, _ = write_pipeline(
        tmp_path, {"cam": {"type": "test_pattern", "params": {"count": "many"}}}
    )
    proc = launch(pipeline)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert "nodes.cam.params" in out and "count" in out and "int" in out


def _beltgrip(*argv: str, cwd: Path | None = None, timeout: float = 120) -> tuple[int, str]:
    r = subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    return r.returncode, r.stdout + r.stderr


def test_a_bare_name_in_pipelines_is_launched_as_the_help_promises(tmp_path: Path) -> None:
    """`beltgrip launch sim` failed ("no such pipeline file") although the help says a
    name in pipelines/ works; from any folder, with or without the suffix."""
    for name in ("sim", "sim.toml"):
        rc, out = _beltgrip("launch", name, "--check", cwd=tmp_path)
        assert rc == 0, out
        assert "sim: sim (workstation)" in out and "recorder: recorder" in out, out


def test_an_unknown_pipeline_name_lists_the_known_ones(tmp_path: Path) -> None:
    rc, out = _beltgrip("launch", "simm", "--check", cwd=tmp_path)
    assert rc == 2, out
    assert "simm: no such pipeline file" in out and "sim, " in out, out
    assert "Traceback" not in out


def test_a_relative_recorder_output_lands_in_the_working_directory(tmp_path: Path) -> None:
    """A run's output is the user's: relative to where `launch` runs (the shipped
    pipelines write runs/, ignored by git), never beside the pipeline file, which wrote
    28 MB of sim recordings into the source tree's pipelines/recordings/."""
    pipes, work = tmp_path / "pipes", tmp_path / "work"
    pipes.mkdir()
    work.mkdir()
    pipeline, _ = write_pipeline(
        pipes,
        {
            "cam": {
                "type": "test_pattern",
                "on_exit": "stop_all",
                "params": {"count": 5, "width": 32, "height": 24, "start_delay_s": 1.0},
            },
            "recorder": {"type": "recorder", "params": {"output": "runs/rec-{time}.mcap"}},
        },
    )
    rc, out = _beltgrip("launch", str(pipeline), cwd=work)
    assert rc == 0, out
    written = list(work.glob("runs/rec-*.mcap"))
    assert len(written) == 1, (sorted(p.name for p in tmp_path.rglob("*")), out)
    assert not (pipes / "runs").exists(), out
    assert str(written[0]) in out  # the recorder says where it writes
    # the source's end stops the pipeline: the launcher put the recorder, in the idle class
    # while it ran, back in the normal one before it asked it to stop
    assert "[recorder] stopping in the normal scheduling class" in out, out


def test_a_recorder_enters_the_idle_class_once_subscribed_every_thread(tmp_path: Path) -> None:
    """Under `beltgrip launch`, the recorder (BACKGROUND) starts in the normal class, so a
    busy CPU cannot hold its start-up back past the sources' first frames, and moves to
    the idle class once it has subscribed: every thread, Zenoh's started before that
    included (bus/priority.idle_priority)."""
    from helpers import stop_launch, wait_until

    out = tmp_path / "rec.mcap"
    pipeline, _ = write_pipeline(
        tmp_path, {"recorder": {"type": "recorder", "params": {"output": str(out)}}}
    )
    proc = launch(pipeline)
    lines, reader = _collect(proc)
    try:
        assert wait_until(lambda: any("[recorder] recording" in ln for ln in lines), 30), lines
        pid = _pids(lines)["recorder"]

        def classes() -> set[int]:
            return {os.sched_getscheduler(int(t)) for t in os.listdir(f"/proc/{pid}/task")}

        assert len(os.listdir(f"/proc/{pid}/task")) > 1  # Zenoh's threads, the writer's
        assert wait_until(lambda: classes() == {os.SCHED_IDLE}, 10), classes()
    finally:
        code = stop_launch(proc, lines)
        reader.join(2)
    assert code == 0, lines
    assert any("[recorder] stopping in the normal scheduling class" in ln for ln in lines)


def test_an_idle_class_node_is_put_back_in_the_normal_class_for_its_stop() -> None:
    """bus/priority.normal_priority, which the launcher applies to a background node (the
    recorder) before asking it to stop: every thread of the process, those started after
    it went idle included, leaves SCHED_IDLE, so that a CPU kept busy by other work cannot
    starve the stop (before: the recorder killed after the grace period, no file)."""
    from beltgrip.bus.priority import normal_priority

    code = (
        "import os, sys, threading, time\n"
        "from beltgrip.bus.priority import lower_priority\n"
        "lower_priority()\n"
        "threading.Thread(target=time.sleep, args=(60,), daemon=True).start()\n"
        "print('ready', flush=True)\n"
        "time.sleep(60)\n"
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        tids = [int(t) for t in os.listdir(f"/proc/{child.pid}/task")]
        assert len(tids) >= 2
        assert {os.sched_getscheduler(t) for t in tids} == {os.SCHED_IDLE}
        assert normal_priority(child.pid) == []
        assert {os.sched_getscheduler(t) for t in tids} == {os.SCHED_OTHER}
        assert normal_priority(child.pid) == []  # again: nothing to do, no problem
    finally:
        child.kill()
        child.wait()
    assert normal_priority(child.pid) == [
        f"threads of {child.pid} not listed: [Errno 2] No such file or directory: "
        f"'/proc/{child.pid}/task'"
    ]

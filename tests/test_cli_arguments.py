"""Bad arguments to the verbs: a clear line naming what was wrong, exit status 2, no
traceback, and nothing run (no trial, no bus); an eval resume never mixes settings."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import endpoint, free_port

REPO = Path(__file__).resolve().parent.parent
RECORDING = REPO / "recordings" / "success.mcap"
# one quick in-process trial: a few seconds
QUICK = ["--quick", "--objects", "circle", "--methods", "A", "--sizes", "large"]


def _beltgrip(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", *args],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


def _bad_argument(r: subprocess.CompletedProcess[str], named: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert named in r.stderr, r.stderr[-2000:]
    assert "Traceback" not in r.stderr, r.stderr[-2000:]


def test_eval_resume_refuses_other_settings(tmp_path: Path) -> None:
    """A 3-deg run's trial must not count in a 360-deg (or other seed) experiment."""
    out = tmp_path / "ev"
    r = _beltgrip("eval", *QUICK, "--goal-deg", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    settings = json.loads((out / "settings.json").read_text())
    assert settings["goal_deg"] == 3.0 and settings["seed"] == 0
    _bad_argument(_beltgrip("eval", *QUICK, "--out", str(out)), "--goal-deg")
    r = _beltgrip("eval", *QUICK, "--goal-deg", "3", "--seed", "7", "--out", str(out))
    _bad_argument(r, "--seed")
    assert len((out / "trials.jsonl").read_text().splitlines()) == 1  # nothing was added
    r = _beltgrip("eval", *QUICK, "--goal-deg", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr  # the same settings resume


def test_eval_resume_refuses_other_pipeline_parameters(tmp_path: Path) -> None:
    out = tmp_path / "ev"
    r = _beltgrip("eval", *QUICK, "--goal-deg", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    text = (REPO / "pipelines" / "sim.toml").read_text()
    changed = tmp_path / "gain.toml"
    text = text.replace('hand = "hand.toml"', f'hand = "{REPO / "pipelines" / "hand.toml"}"')
    changed.write_text(text.replace('method = "proposed"', 'method = "proposed"\nK_theta = 0.45'))
    r = _beltgrip("eval", *QUICK, "--goal-deg", "3", "--pipeline", str(changed), "--out", str(out))
    _bad_argument(r, "controller.K_theta")


def test_eval_resumes_an_old_folder_without_settings_with_a_warning(tmp_path: Path) -> None:
    """Folders from before settings.json (results/) resume, warned; --compare reads them."""
    out = tmp_path / "ev"
    r = _beltgrip("eval", *QUICK, "--goal-deg", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    (out / "settings.json").unlink()
    r = _beltgrip("eval", *QUICK, "--goal-deg", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "warning" in r.stderr and "no settings.json" in r.stderr, r.stderr
    assert len((out / "trials.jsonl").read_text().splitlines()) == 1  # reused, not rerun
    a, b = REPO / "results" / "eval-full", REPO / "results" / "eval-friction-x1.0"
    r = _beltgrip("eval", "--compare", str(a), str(b))
    assert r.returncode == 0 and "common trials" in r.stdout, r.stderr


def test_regress_undecodable_file_is_exit_2_and_the_folder_goes_on(tmp_path: Path) -> None:
    folder = tmp_path / "recs"
    folder.mkdir()
    fox = folder / "a_foxglove.mcap"
    r = _beltgrip("export", "--format", "foxglove", str(RECORDING), str(fox))
    assert r.returncode == 0, r.stderr
    shutil.copy(RECORDING, folder / "b_session.mcap")
    r = _beltgrip("regress", str(folder), timeout=300)
    _bad_argument(r, "a_foxglove.mcap")
    assert "b_session.mcap:" in r.stdout, r.stdout[-2000:]  # the next file was regressed
    assert "2 files:" in r.stdout and "1 not usable" in r.stdout, r.stdout[-2000:]


@pytest.mark.parametrize("verb", ["demo", "eval"])
@pytest.mark.parametrize("goal", ["-5", "0", "0.5", "nan", "inf", "3700"])  # 3700: over 10 rev
def test_bad_goal_is_refused_up_front(verb: str, goal: str, tmp_path: Path) -> None:
    extra = QUICK if verb == "eval" else ["--object", "circle", "--method", "A", "--no-video"]
    r = _beltgrip(verb, *extra, "--goal-deg", goal, "--out", str(tmp_path / "o"))
    _bad_argument(r, "--goal-deg")
    assert not (tmp_path / "o" / "trials.jsonl").exists()


@pytest.mark.parametrize("n", ["0", "-1"])
def test_eval_needs_at_least_one_trial(n: str, tmp_path: Path) -> None:
    r = _beltgrip("eval", "--objects", "circle", "--trials", n, "--out", str(tmp_path / "o"))
    _bad_argument(r, "--trials")


def test_demo_negative_seed_is_refused(tmp_path: Path) -> None:
    args = ["--object", "circle", "--method", "A", "--goal-deg", "3", "--no-video"]
    r = _beltgrip("demo", *args, "--seed", "-1", "--out", str(tmp_path / "o"))
    _bad_argument(r, "--seed")
    assert not (tmp_path / "o").exists()  # no pipeline was started


@pytest.mark.parametrize(
    "args",
    [
        ["info", "{missing}"],
        ["info", str(RECORDING), "{missing}"],
        ["export", "{missing}", "{tmp}/out.mcap", "--format", "foxglove"],
        ["export", "{missing}", "{tmp}/out.mp4", "--format", "mp4"],
        ["recover", "{missing}", "{tmp}/out.mcap"],
        ["compress", "{missing}"],
    ],
)
def test_missing_input_is_a_bad_argument(args: list[str], tmp_path: Path) -> None:
    missing = str(tmp_path / "no-such.mcap")
    r = _beltgrip(*(a.format(missing=missing, tmp=tmp_path) for a in args))
    _bad_argument(r, missing)
    assert "no such file" in r.stderr
    assert not r.stdout  # nothing was read, not even the file that exists


@pytest.mark.parametrize("share", ["0", "-0.3", "inf", "nan"])
def test_record_cpu_share_is_checked_before_the_bus(share: str, tmp_path: Path) -> None:
    nowhere = endpoint(free_port())
    out = tmp_path / "r.mcap"
    r = _beltgrip("record", "-o", str(out), "--cpu-share", share, "--connect", nowhere)
    _bad_argument(r, "--cpu-share")
    assert not out.exists()


@pytest.mark.parametrize(
    ("option", "message"),
    [(["--rate", "0"], "rate must be > 0"), (["--start-offset", "-5"], "start offset")],
)
def test_replay_options_are_checked_before_the_bus(option: list[str], message: str) -> None:
    """No router listens on the port: the error must be the option's, not a timeout."""
    nowhere = endpoint(free_port())
    r = _beltgrip("replay", str(RECORDING), *option, "--connect", nowhere, timeout=60)
    _bad_argument(r, message)
    assert "bus" not in r.stderr, r.stderr


@pytest.mark.parametrize("verb", ["demo", "eval"])
@pytest.mark.parametrize("where", ["under-a-file", "a-file", "proc"])
def test_unwritable_out_is_a_bad_argument(verb: str, where: str, tmp_path: Path) -> None:
    """Before: a traceback and exit 1 (the first writer failing, after the work). Now
    exit 2 with the path named, before any trial or pipeline (as root too: /proc)."""
    (tmp_path / "file").write_text("not a folder")
    out = {
        "under-a-file": tmp_path / "file" / "out",
        "a-file": tmp_path / "file",
        "proc": Path("/proc/beltgrip-out-test"),
    }[where]
    extra = QUICK if verb == "eval" else ["--object", "circle", "--method", "A", "--no-video"]
    r = _beltgrip(verb, *extra, "--goal-deg", "15", "--out", str(out))
    _bad_argument(r, f"--out {out}")
    assert f"beltgrip {verb}: --out" in r.stderr
    assert "cannot write there" in r.stderr or "is a file, not a folder" in r.stderr

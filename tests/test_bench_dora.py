"""The optional dora-rs section of `beltgrip bench` (issue 20): skipped with its reason
where dora-rs is missing, never a figure; where it is installed, a short run answers
every frame. No timing is asserted (a benchmark measures, a test asserts behaviour)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from beltgrip.bench import dora, report, suite

MISSING = "beltgrip_test_no_such_dora"  # a module that does not exist: dora "not installed"


def test_missing_dora_is_skipped_with_the_install_line() -> None:
    assert dora.unavailable(MISSING) == dora.NOT_INSTALLED
    assert "pip install dora-rs==1.1.0 dora-rs-cli==1.1.0" in dora.NOT_INSTALLED
    # the section's own check, before anything is rendered or started
    assert dora.measure(rates_hz=[30.0], seconds=1.0, module=MISSING) == {
        "skipped": dora.NOT_INSTALLED
    }


def test_section_skips_in_an_environment_without_dora_nor_pyarrow() -> None:
    """As on a machine where neither was installed (pyarrow comes with dora-rs): the
    script imports, checks and prints the reason alone, exit 0."""
    hide = "import sys; sys.modules['dora'] = sys.modules['pyarrow'] = None; "
    run = "from beltgrip.bench import dora; raise SystemExit(dora.main(['--seconds', '1']))"
    p = subprocess.run(
        [sys.executable, "-c", hide + run], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 0, p.stderr[-3000:]
    assert json.loads(p.stdout) == {"skipped": dora.NOT_INSTALLED}


def test_suite_reports_a_skipped_section_not_a_failure_nor_a_number(monkeypatch) -> None:
    """The registered section's child, run for real with its check pointed at a missing
    module: ok, `skipped` with the reason, no result; the target is not measured."""
    base = suite.SECTIONS["dora"]
    sec = suite.Section(
        "dora", base.what, lambda k: base.argv(k) + ["--dora-module", MISSING], base.timeout_s
    )
    monkeypatch.setitem(suite.SECTIONS, "dora", sec)
    doc = suite.run_suite(["dora"], scale=0.05, progress=None)
    got = doc["sections"]["dora"]
    assert got["ok"] is True and got["skipped"] == dora.NOT_INSTALLED and "result" not in got
    for name in (report.DORA_TARGET, report.DORA_TARGET_NO_RECORDER):
        assert doc["targets"][name] == {"value": {"skipped": dora.NOT_INSTALLED}, "met": None}
    rows = report.table_rows(doc)
    assert ("dora: skipped", dora.NOT_INSTALLED, "") in rows
    assert not any(r[0].startswith("dora-rs ") for r in rows)  # no figure row


def _ftc(p50: float, p99: float) -> dict[str, object]:
    return {"frame_to_command": {"n": 10, "p50_ms": p50, "p99_ms": p99, "max_ms": p99}}


def test_versus_dora_needs_both_faster_at_every_rate() -> None:
    ours = {"recorder": True, "phases": {"30fps": _ftc(2.0, 5.0), "90fps": _ftc(2.0, 5.0)}}
    theirs = {"30fps": _ftc(2.5, 9.0), "90fps": _ftc(2.1, 19.0)}
    faster = {"recorder": True, "phases": theirs}
    t = report.versus_dora(ours, faster)
    assert t["met"] is True and t["value"]["with_recorder"] is True
    assert t["value"]["90fps"]["dora_p99_ms"] == 19.0
    # lower p50 but not p99 at one rate: missed
    mixed = {"recorder": True, "phases": {"30fps": _ftc(2.5, 9.0), "90fps": _ftc(2.1, 4.0)}}
    t = report.versus_dora(ours, mixed)
    assert t["met"] is False and t["value"]["90fps"]["ours_faster_at_both"] is False
    # not the same graph (a recorder on one side only): no verdict, whichever is faster
    for bare in ({"recorder": False, "phases": theirs}, {"phases": theirs}):
        assert report.versus_dora(ours, bare) == {"value": None, "met": None}
    # nothing to compare: not measured, never a pass
    assert report.versus_dora(ours, None) == {"value": None, "met": None}
    assert report.versus_dora(None, faster) == {"value": None, "met": None}


def test_targets_and_rows_pair_each_dora_run_with_ours_on_the_same_graph() -> None:
    """With the recorder: the e2e section against dora's graph with its recorder; without:
    the dora section's own pair. Each row and target compares like with like."""

    def ph(p50: float, p99: float) -> dict[str, object]:
        return {**_ftc(p50, p99), "lost_at_perception": 0, "lost_at_controller": 0}

    e2e = {"recorder": True, "phases": {"90fps": ph(4.0, 8.0)}}
    d = {
        "recorder": True,
        "phases": {"90fps": ph(4.5, 7.0)},  # ours slower at p99
        "without_recorder": {"recorder": False, "phases": {"90fps": ph(4.4, 9.0)}},
        "ours_without_recorder": {"recorder": False, "phases": {"90fps": ph(3.9, 6.0)}},
    }
    doc = {"sections": {"e2e": {"ok": True, "result": e2e}, "dora": {"ok": True, "result": d}}}
    t = doc["targets"] = report.targets(doc["sections"])
    assert t[report.DORA_TARGET]["met"] is False
    assert t[report.DORA_TARGET]["value"]["90fps"]["dora_p99_ms"] == 7.0
    assert t[report.DORA_TARGET_NO_RECORDER]["met"] is True
    assert t[report.DORA_TARGET_NO_RECORDER]["value"]["90fps"]["dora_p99_ms"] == 9.0
    rows = {r[0]: r[1:] for r in report.table_rows(doc) if r[0].startswith("dora-rs ")}
    assert rows == {
        "dora-rs 90fps recorder on ms p50 / p99 / max, lost": (
            "4.5 / 7.0 / 7.0, 0",
            "ours 4.0 / 8.0 (not faster at both)",
        ),
        "dora-rs 90fps without recorder ms p50 / p99 / max, lost": (
            "4.4 / 9.0 / 9.0, 0",
            "ours 3.9 / 6.0 (ours faster at both)",
        ),
    }


@pytest.mark.skipif(dora.unavailable() is not None, reason="dora-rs not installed")
def test_short_run_on_dora_answers_every_frame() -> None:
    p = subprocess.run(
        [sys.executable, "-m", "beltgrip.bench.dora", "--rates", "30", "--seconds", "1"]
        + ["--warmup", "0.5", "--pool", "4", "--no-baseline"],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout)
    assert out["framework"]["dora-rs"] is not None and "ours_without_recorder" not in out
    assert out["recorder"] is True and "without_recorder" not in out
    # the graph's recorder took every frame the camera sent (the warm-up's included)
    rec = out["recorder_file"]
    assert rec["received"] == rec["written"] >= 30 and rec["dropped"] == rec["seq_gaps"] == 0
    ph = out["phases"]["30fps"]
    f = ph["frame_to_command"]
    assert ph["published"] == 30 and f["n"] == ph["published"]  # every frame answered
    assert ph["lost_at_perception"] == 0 and ph["lost_at_controller"] == 0
    assert all(math.isfinite(f[k]) for k in ("p50_ms", "p99_ms", "max_ms", "mean_ms"))
    assert out["bad_messages"] == 0 and out["observations_found"] > 0
    # the per-stage breakdown adds up to each frame's whole path, as e2e's does
    st = ph["stages"]
    assert st["frames"] + st["incomplete"] == ph["published"]
    assert list(st["stages"]) == [name for name, _, _ in dora.STAGES]
    total = sum(v["mean_ms"] for v in st["stages"].values())
    assert abs(total - st["whole_path"]["mean_ms"]) < 0.001 * len(st["stages"])

"""`beltgrip sweep`, through the CLI: a folder per value holding a complete eval run, and a
side-by-side table, JSON and plot that match those runs."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

from beltgrip.eval.report import load_records, rates
from beltgrip.hand import DEFAULT_HAND_FILE
from beltgrip.toml_text import tables

GRID = ["--methods", "proposed", "--objects", "square", "--sizes", "large", "--trials", "2"]
GRID += ["--goal-deg", "20"]


def _sweep(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "beltgrip.cli", "sweep", *args, *GRID, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_a_two_value_sweep_writes_a_run_per_value_and_the_table_of_them(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    p = _sweep(out, "--set", "hand.belt_rubber.friction_on_pla=0.9,0.3", "--jobs", "2")
    assert p.returncode == 0, p.stderr[-3000:]
    folders = ["hand.belt_rubber.friction_on_pla=0.9", "hand.belt_rubber.friction_on_pla=0.3"]
    doc = json.loads((out / "sweep.json").read_text())
    assert [row["folder"] for row in doc["points"]] == folders
    md = (out / "sweep.md").read_text()
    assert (out / "sweep.png").stat().st_size > 0
    for folder, row in zip(folders, doc["points"], strict=True):
        run = out / folder
        # the point's own hand file, with the value, and everything else as shipped
        hand = tomllib.loads((run / "hand.toml").read_text())
        shipped = tomllib.loads(DEFAULT_HAND_FILE.read_text())
        assert hand["belt_rubber"]["friction_on_pla"] == row["point"][folders[0].split("=")[0]]
        shipped["belt_rubber"]["friction_on_pla"] = hand["belt_rubber"]["friction_on_pla"]
        assert hand == shipped
        records = load_records(run)
        assert len(records) == 2 and all(r["outcome"] != "error" for r in records)
        assert (run / "table5.md").exists() and (run / "trials.jsonl").exists()
        want = rates(records)
        assert row["success_pct"] == want["success"]["total"]
        assert row["drop_pct"] == want["drop"]["total"]
        value = row["point"]["hand.belt_rubber.friction_on_pla"]
        line = next(x for x in md.splitlines() if x.startswith(f"| {value} |"))
        assert f"| {want['success']['total']['proposed']:.1f} |" in line
    # the friction reached the trials: the two points' runs are not the same run
    a, b = (load_records(out / f) for f in folders)
    assert [r["final_angle_deg"] for r in a] != [r["final_angle_deg"] for r in b]


def test_a_path_that_names_nothing_is_refused_before_any_trial(tmp_path: Path) -> None:
    p = _sweep(tmp_path / "a", "--set", "hand.belt_rubber.frictoin=1,2")
    assert p.returncode == 2 and "no belt_rubber.frictoin" in p.stderr, p.stderr
    p = _sweep(tmp_path / "b", "--set", "nodes.sim.params.sim.segmentz=12,24")
    assert p.returncode == 2 and "segmentz" in p.stderr, p.stderr
    p = _sweep(tmp_path / "c", "--set", "nodes.sim.params.sim.belt_segments")
    assert p.returncode == 2 and "expected PATH=V1,V2" in p.stderr, p.stderr
    assert not (tmp_path / "a" / "hand.belt_rubber.frictoin=1" / "trials.jsonl").exists()


def test_the_hand_file_written_back_reads_the_same() -> None:
    raw = tomllib.loads(DEFAULT_HAND_FILE.read_text())
    assert tomllib.loads(tables(raw)) == raw

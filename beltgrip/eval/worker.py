"""The trial-running side of an evaluation, in whichever process runs trials: the
`--jobs` pool's workers, the driver itself with --jobs 1, a Ray cluster's workers
(beltgrip/eval/cluster.py). Each process loads the pipeline once."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from beltgrip.eval.report import ERROR
from beltgrip.eval.trial import TrialSpec, run_in_process, trial_pipeline
from beltgrip.pipeline import Pipeline, load_pipeline

_BASE: Pipeline | None = None
_GOAL: float | None = None
_LOADED: tuple[str, float | None] | None = None


def init_worker(pipeline_file: str, goal_deg: float | None) -> None:
    """Load the pipeline for the trials to come (a pool's initializer)."""
    global _BASE, _GOAL, _LOADED
    _BASE = load_pipeline(pipeline_file)
    _GOAL = goal_deg
    _LOADED = (pipeline_file, goal_deg)


def loaded_pipeline() -> tuple[str, float | None] | None:
    """(pipeline file, goal) this worker process has loaded, or None (a Ray worker runs
    tasks of several runs in turn: it reloads when they differ)."""
    return _LOADED


def error_record(spec: TrialSpec, exc: BaseException) -> dict[str, Any]:
    """The record of a trial that raised instead of ending: outcome "error" with the
    message, and None where a measurement would be (it measured nothing; a 0.0 would
    read as an angle). beltgrip.eval.report keeps it out of every figure."""
    return {
        **asdict(spec),
        "outcome": ERROR,
        "detail": f"{type(exc).__name__}: {exc}",
        "final_angle_deg": None,
        "max_angle_deg": None,
        "duration_s": None,
        "frames": None,
        "loop_fps": None,
    }


def run_one(spec_d: dict[str, Any]) -> dict[str, Any]:
    """One trial's record (an errored one if it raised), with the loaded pipeline."""
    assert _BASE is not None
    spec = TrialSpec(**spec_d)
    try:
        return run_in_process(trial_pipeline(_BASE, spec, _GOAL), spec).record()
    except Exception as exc:  # one broken trial must not end the experiment
        return error_record(spec, exc)

"""The experiment grid: methods x objects x sizes x trials, resumable, in parallel.

Results go to `<out>/trials.jsonl` one line per finished trial (appended as each ends,
so an interrupted run loses nothing and a rerun with the same --out skips what is done),
then `results.json`, `table5.md`, `table6.md` and the plots (beltgrip.eval.report).
"""

from __future__ import annotations

import json
import multiprocessing as mp
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

from beltgrip.eval.trial import (
    TrialSpec,
    record_key,
    run_in_process,
    trial_pipeline,
    trial_seed,
)
from beltgrip.pipeline import Pipeline, load_pipeline
from beltgrip.progress import Progress


def grid(
    methods: list[str],
    objects: list[str],
    sizes: list[str],
    trials: int,
    base_seed: int,
    shapes_file: str = "",
) -> list[TrialSpec]:
    return [
        TrialSpec(m, o, s, t, trial_seed(base_seed, o, s, t), shapes_file)
        for o in objects
        for s in sizes
        for t in range(trials)
        for m in methods
    ]


def load_done(path: Path) -> dict[str, dict[str, Any]]:
    """Finished trials of an earlier run; a torn last line (a killed run) is ignored."""
    done: dict[str, dict[str, Any]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            done[record_key(rec)] = rec
    return done


# Worker state: each process loads the pipeline once.
_BASE: Pipeline | None = None
_GOAL: float | None = None


def _init_worker(pipeline_file: str, goal_deg: float | None) -> None:
    global _BASE, _GOAL
    _BASE = load_pipeline(pipeline_file)
    _GOAL = goal_deg


def _run_one(spec_d: dict[str, Any]) -> dict[str, Any]:
    assert _BASE is not None
    spec = TrialSpec(**spec_d)
    try:
        return run_in_process(trial_pipeline(_BASE, spec, _GOAL), spec).record()
    except Exception as exc:  # one broken trial must not end the experiment
        return {
            **spec_d,
            "outcome": "error",
            "detail": f"{type(exc).__name__}: {exc}",
            "final_angle_deg": 0.0,
            "max_angle_deg": 0.0,
            "duration_s": 0.0,
            "frames": 0,
            "loop_fps": 0.0,
        }


def run_grid(
    specs: list[TrialSpec],
    out: Path,
    pipeline_file: str,
    jobs: int = 1,
    goal_deg: float | None = None,
    bus: bool = False,
) -> list[dict[str, Any]]:
    out.mkdir(parents=True, exist_ok=True)
    log = out / "trials.jsonl"
    done = load_done(log)
    todo = [s for s in specs if s.key not in done]
    bar = Progress(len(specs), "eval")
    bar.done = len(specs) - len(todo)
    with log.open("a") as f:
        for rec in _results(todo, out, pipeline_file, jobs, goal_deg, bus):
            f.write(json.dumps(rec) + "\n")
            f.flush()
            done[f"{rec['method']}/{rec['object']}/{rec['size']}/{rec['trial']}"] = rec
            bar.advance(note=f"{rec['method']} {rec['object']}/{rec['size']}: {rec['outcome']}")
    if not todo:
        bar.advance(0)
    return [done[s.key] for s in specs]


def _results(
    todo: list[TrialSpec],
    out: Path,
    pipeline_file: str,
    jobs: int,
    goal: float | None,
    bus: bool,
) -> Iterator[dict[str, Any]]:
    if bus:
        from beltgrip.eval.bus_trial import run_over_bus

        base = load_pipeline(pipeline_file)
        for spec in todo:
            run_dir = out / "bus" / spec.key.replace("/", "_")
            yield run_over_bus(trial_pipeline(base, spec, goal), spec, run_dir).record()
        return
    if jobs <= 1:
        _init_worker(pipeline_file, goal)
        for spec in todo:
            yield _run_one(asdict(spec))
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(jobs, initializer=_init_worker, initargs=(pipeline_file, goal)) as pool:
        yield from pool.imap_unordered(_run_one, [asdict(s) for s in todo])

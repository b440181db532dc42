"""The experiment grid: methods x objects x sizes x trials, resumable, in parallel.

Results go to `<out>/trials.jsonl` one line per finished trial (appended as each ends,
so an interrupted run loses nothing and a rerun with the same --out skips what is done),
then `results.json`, `table5.md`, `table6.md` and the plots (beltgrip.eval.report).
A trial that raises, in-process or over the bus, becomes an `error_record` (its message,
no angles) and the grid goes on; a rerun into the same --out runs it again.
A trial is known there by method/object/size/trial only, so `<out>/settings.json` holds
what else decides its result (goal, base seed, parameters, shapes): a rerun with other
settings is refused rather than mixing two experiments in one table.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import sys
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import msgspec

from beltgrip.eval import worker
from beltgrip.eval.report import ERROR
from beltgrip.eval.trial import (
    TrialSpec,
    node_of_type,
    record_key,
    trial_pipeline,
    trial_seed,
)
from beltgrip.pipeline import load_pipeline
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


SETTINGS_FILE = "settings.json"

# The compared settings, each named in an error by the option that sets it. The pipeline's
# and the shapes file's paths are recorded too but not compared: the same parameters from
# another path (a copy, another working directory) give the same trials.
_SETTING_NAMES = {
    "goal_deg": "--goal-deg",
    "seed": "--seed",
    "params": "the pipeline's parameters",
    "hand": "the hand file",
    "shapes_sha256": "the --shapes-file content",
}


class SettingsError(ValueError):
    """An --out folder whose finished trials were run with other settings."""


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_settings(
    pipeline_file: str, goal_deg: float | None, base_seed: int, shapes_file: str = ""
) -> dict[str, Any]:
    """What decides a trial's result besides its spec, as JSON: the effective goal, the
    base seed, the simulator's, perception's and controller's parameters, the hand, the
    shapes file's content. (The pipeline's other nodes, --jobs and --bus do not.)"""
    base = load_pipeline(pipeline_file)
    types = ("sim", "perception", "controller")
    params = {t: msgspec.to_builtins(base.params[node_of_type(base, t)]) for t in types}
    shapes = Path(shapes_file).resolve() if shapes_file else None
    settings = {
        "goal_deg": params["sim"]["sim"]["goal_deg"] if goal_deg is None else goal_deg,
        "seed": base_seed,
        "pipeline": str(base.path),
        "params": params,
        "hand": msgspec.to_builtins(base.hand()),
        "shapes_file": str(shapes) if shapes else "",
        "shapes_sha256": _sha256(shapes) if shapes else "",
    }
    result: dict[str, Any] = json.loads(json.dumps(settings))  # as it reads back
    return result


def _diff(a: Any, b: Any, where: str = "") -> list[str]:
    """`path: A there, B now` for each leaf where two JSON values differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(a.keys() | b.keys(), key=str):
            out += _diff(a.get(k), b.get(k), f"{where}.{k}" if where else str(k))
        return out
    return [] if a == b else [f"{where + ': ' if where else ''}{a!r} there, {b!r} now"]


def settings_differences(earlier: dict[str, Any], now: dict[str, Any]) -> list[str]:
    """Each compared setting that differs, named by its option, with both values."""
    found = []
    for key, name in _SETTING_NAMES.items():
        leaves = _diff(earlier.get(key), now.get(key))
        if leaves:
            more = f" and {len(leaves) - 3} more" if len(leaves) > 3 else ""
            found.append(f"{name} ({', '.join(leaves[:3])}{more})")
    return found


def claim_out(out: Path, settings: dict[str, Any], n_done: int) -> str | None:
    """Record the run's settings in `out`, or SettingsError if its `n_done` finished trials
    were run with other ones. A folder of an older beltgrip (trials, no settings file) has
    unknown settings: resumed, with the warning returned, and left without the file."""
    path = out / SETTINGS_FILE
    if n_done and path.exists():
        try:
            earlier = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SettingsError(f"{path}: unreadable ({exc})") from None
        if not isinstance(earlier, dict):
            raise SettingsError(f"{path}: not a settings object")
        differ = settings_differences(earlier, settings)
        if differ:
            raise SettingsError(
                f"{out} holds {n_done} trial(s) run with other settings: "
                f"{'; '.join(differ)}. Use another --out, or the same settings to resume"
            )
    elif n_done:
        return (
            f"{out} holds {n_done} trial(s) but no {SETTINGS_FILE} (an older beltgrip): "
            "their settings are unknown, resuming as if they were these"
        )
    path.write_text(json.dumps(settings, indent=2) + "\n")
    return None


def run_grid(
    specs: list[TrialSpec],
    out: Path,
    pipeline_file: str,
    jobs: int = 1,
    goal_deg: float | None = None,
    bus: bool = False,
    base_seed: int = 0,
    ray_address: str = "",
) -> list[dict[str, Any]]:
    """Run what `out` does not hold yet, in `jobs` local processes or, `ray_address`, as
    tasks of that Ray cluster (beltgrip/eval/cluster.py). SettingsError, before any trial
    runs, if its finished trials were run with other settings (`claim_out`)."""
    out.mkdir(parents=True, exist_ok=True)
    log = out / "trials.jsonl"
    done = load_done(log)
    shapes_file = specs[0].shapes_file if specs else ""
    settings = run_settings(pipeline_file, goal_deg, base_seed, shapes_file)
    warning = claim_out(out, settings, len(done))
    if warning:
        print(f"beltgrip eval: warning: {warning}", file=sys.stderr)
    # an errored trial has no result: a rerun runs it again (its new line wins on load)
    todo = [s for s in specs if s.key not in done or done[s.key]["outcome"] == ERROR]
    bar = Progress(len(specs), "eval")
    bar.done = len(specs) - len(todo)
    with log.open("a") as f:
        for rec in _results(todo, out, pipeline_file, jobs, goal_deg, bus, ray_address):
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
    ray_address: str = "",
) -> Iterator[dict[str, Any]]:
    if ray_address:
        from beltgrip.eval import cluster

        yield from cluster.results(todo, pipeline_file, goal, ray_address)
        return
    if bus:
        from beltgrip.eval.bus_trial import run_over_bus

        base = load_pipeline(pipeline_file)
        for spec in todo:
            run_dir = out / "bus" / spec.key.replace("/", "_")
            try:
                yield run_over_bus(trial_pipeline(base, spec, goal), spec, run_dir).record()
            except Exception as exc:  # as in-process: the grid goes on, the error is listed
                yield worker.error_record(spec, exc)
        return
    if jobs <= 1:
        worker.init_worker(pipeline_file, goal)
        for spec in todo:
            yield worker.run_one(asdict(spec))
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(jobs, initializer=worker.init_worker, initargs=(pipeline_file, goal)) as pool:
        yield from pool.imap_unordered(worker.run_one, [asdict(s) for s in todo])

"""Trials as Ray tasks: `beltgrip eval --ray ADDRESS` (the optional `cluster` extra).

The grid, the seeds, the results file, resuming and the settings check are run_grid's, as
with `--jobs`; only where a trial runs changes. Each trial is one task, and its worker runs
the same `worker.run_one` a `--jobs` worker runs (the in-process loop, deterministic given the
spec), so a trial's record is the same on a cluster as in a local pool of the same CPU
type. The driver writes each record to trials.jsonl when its task completes, in
completion order, and feeds the progress bar.

Addresses: `local` starts a Ray instance on this machine for the run (its CPUs, no
dashboard) and stops it after; `auto` joins the cluster this machine belongs to;
`ray://host:10001` joins one through its client server. Workers must have this project
installed at the same version, with the pipeline and hand files at the same paths (a
shared filesystem, or the same checkout at the same place): checked when the run starts,
by a task that reports its version and reads the pipeline (`check_workers`).

Failures:
- a worker that dies mid-trial (killed, out of memory, its node lost) fails its task,
  which Ray runs again elsewhere (`TASK_RETRIES`); the record is written once, when the
  one successful attempt returns, so a trial is never counted twice;
- a trial that raises is an errored record (as in-process), not a retry: the same spec
  would raise again;
- if the driver dies, the cluster's tasks for it are cancelled by Ray; trials.jsonl holds
  every trial that had finished, and a rerun into the same --out runs only the rest.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import asdict
from typing import Any

from beltgrip.eval import worker
from beltgrip.eval.trial import TrialSpec
from beltgrip.pipeline import load_pipeline
from beltgrip.recording.provenance import git_revision, project_version

TASK_RETRIES = 3  # runs of a task whose worker died before Ray gives up on it


class ClusterError(RuntimeError):
    """Ray is missing, the cluster cannot be joined, or its workers differ from here."""


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ClusterError(
            "--ray needs Ray: pip install 'beltgrip[cluster]' (or use --jobs)"
        ) from None
    return ray


def connect(address: str) -> Any:
    """Join (or, `local`, start) the cluster; returns the ray module."""
    ray = _ray()
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
    try:
        if address == "local":
            ray.init(num_cpus=os.cpu_count(), **kwargs)
        else:
            ray.init(address=address, **kwargs)
    except Exception as exc:  # ConnectionError, ValueError, ray's own: name the address
        raise ClusterError(f"--ray {address}: cannot join the cluster: {exc}") from None
    return ray


def _worker_identity(pipeline_file: str) -> dict[str, str]:
    """What a worker runs: the project's version and revision, and whether it can read
    the pipeline file (and the hand file it names) at this path."""
    try:
        p = load_pipeline(pipeline_file)
        p.hand()
        readable = ""
    except Exception as exc:
        readable = f"{type(exc).__name__}: {exc}"
    return {"version": project_version(), "revision": git_revision(), "pipeline": readable}


def check_workers(ray: Any, pipeline_file: str) -> None:
    """Refuse a cluster whose workers run another version of the project, or cannot
    read the pipeline: their trials would not be this run's."""
    here = {"version": project_version(), "revision": git_revision()}
    there = ray.get(ray.remote(_worker_identity).remote(pipeline_file))
    if there["pipeline"]:
        raise ClusterError(f"a worker cannot read {pipeline_file}: {there['pipeline']}")
    for k in ("version", "revision"):
        if there[k] != here[k]:
            raise ClusterError(
                f"the workers run beltgrip {k} {there[k]}, this machine {here[k]}: "
                "install the same version on the cluster"
            )


def _trial_task(spec_d: dict[str, Any], pipeline_file: str, goal: float | None) -> dict:
    """One trial on a worker: the `--jobs` worker's own function, its pipeline loaded once
    per worker process (Ray reuses workers across tasks)."""
    if worker.loaded_pipeline() != (pipeline_file, goal):
        worker.init_worker(pipeline_file, goal)
    return worker.run_one(spec_d)


def results(
    todo: list[TrialSpec], pipeline_file: str, goal: float | None, address: str
) -> Iterator[dict[str, Any]]:
    """The records of `todo`, as their tasks complete on the cluster at `address`."""
    if not todo:
        return
    pipeline_file = str(load_pipeline(pipeline_file).path)  # a name or path, made absolute
    ray = connect(address)
    try:
        check_workers(ray, pipeline_file)
        task = ray.remote(max_retries=TASK_RETRIES, retry_exceptions=False)(_trial_task)
        spec_of = {task.remote(asdict(s), pipeline_file, goal): s for s in todo}
        pending = list(spec_of)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(ready[0])
            except Exception as exc:  # its workers died TASK_RETRIES + 1 times: no result
                yield worker.error_record(spec_of[ready[0]], exc)
    finally:
        ray.shutdown()

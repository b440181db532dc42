"""Argument checks that several verbs share, so that they agree on what is valid.

Each check runs before any work starts (no pipeline, no bus, no trial), so a bad value
is one clear line naming the option and exit status 2, not a failure deep inside a run.
(The leading underscore keeps this module out of the verb list: beltgrip/cli.py.)
"""

from __future__ import annotations

import argparse
import math
import os
import re
import socket
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from beltgrip.hand import ConfigError

if TYPE_CHECKING:  # imported where used: info, export and recover need no simulator
    from beltgrip.pipeline import Pipeline

# The range of the trial seeds `beltgrip eval` derives (trial.trial_seed: a CRC32 masked
# to 31 bits); a seed given directly (demo --seed) is a trial seed, so it is held to it.
MAX_TRIAL_SEED = 0x7FFFFFFF


def _whole_number(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def positive_int(text: str) -> int:
    """argparse type for counts where 0 or less would run nothing yet look like success."""
    n = _whole_number(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {n}")
    return n


def trial_seed_arg(text: str) -> int:
    """argparse type for a trial's own seed (not eval's base seed, which is hashed into
    this range): numpy's generators refuse a negative one deep inside the simulator."""
    n = _whole_number(text)
    if not 0 <= n <= MAX_TRIAL_SEED:
        raise argparse.ArgumentTypeError(
            f"a trial seed is in 0..{MAX_TRIAL_SEED} (as eval derives them), got {n}"
        )
    return n


def check_goal_deg(base: Pipeline, goal_deg: float | None) -> None:
    """ConfigError naming --goal-deg unless the goal is one the trial can reach: finite,
    beyond the goal tolerance (else the trial is judged won at its start), in the
    direction the pipeline's controller turns and inside the hand's workspace
    (beltgrip.control.workspace: at most 10 revolutions). None (the pipeline's own goal)
    passes."""
    if goal_deg is None:
        return
    from beltgrip.control.workspace import goal_problem
    from beltgrip.eval.trial import node_of_type
    from beltgrip.sim.rules import GOAL_TOLERANCE_DEG

    ctl = base.params[node_of_type(base, "controller")]
    direction = ctl.direction
    sign = 1.0 if direction == "ccw" else -1.0
    if not (math.isfinite(goal_deg) and sign * goal_deg > GOAL_TOLERANCE_DEG):
        want = "above" if sign > 0 else "below"
        bound = sign * GOAL_TOLERANCE_DEG
        raise ConfigError(
            f"--goal-deg must be a finite angle {want} {bound:g} deg (the goal tolerance, "
            f"in the controller's direction {direction!r}), got {goal_deg:g}"
        )
    problem = goal_problem(base.hand(), ctl.X_goal_mm, ctl.Y_goal_mm, math.radians(goal_deg))
    if problem:
        raise ConfigError(f"--goal-deg {goal_deg:g}: {problem}")


def process_node_name(verb: str, given: str | None = None) -> str:
    """The node name a hand-started verb (record, replay) publishes its status under:
    `given` (its --name), or `<verb>-<host>-<pid>`.

    Why not the node type's name ("recorder", "replayer"): a pipeline names its nodes
    that way, and two processes on one status key make both unreadable (interleaved seqs,
    one's counters overwriting the other's; a lock-step simulator waiting for its
    pipeline's recorder could take this one's `subscribed` for it). The host and pid make
    the default unique per process and never a pipeline node's name (identifiers without
    them); characters a key cannot hold become `-`. ConfigError naming --name if `given`
    cannot be part of a key."""
    if given:
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", given):
            raise ConfigError(
                f"--name {given!r}: use letters, digits, '_', '.', '-' only "
                "(it is part of the status key)"
            )
        return given
    return re.sub(r"[^A-Za-z0-9_.-]", "-", f"{verb}-{socket.gethostname()}-{os.getpid()}")


def inputs_exist(verb: str, paths: Iterable[str]) -> bool:
    """Print one line per input file that is missing (or a folder); False if any is.

    A missing input is a bad argument (exit 2), told apart from a file that exists but
    cannot be read (exit 1 in info, export and recover)."""
    ok = True
    for p in paths:
        path = Path(p)
        if not path.exists():
            print(f"beltgrip {verb}: {p}: no such file", file=sys.stderr)
            ok = False
        elif not path.is_file():
            print(f"beltgrip {verb}: {p}: not a file", file=sys.stderr)
            ok = False
    return ok


def writable_out(verb: str, out: Path, stale: Iterable[str] = ()) -> bool:
    """Make the --out folder and check that files can be written in it, removing the
    `stale` outputs a previous run left there; False, after one line naming the path and
    the reason, if not.

    Why up front: an unwritable folder (under a file, in /proc, read-only) otherwise
    surfaces minutes later as a traceback from whichever writer comes first, after the
    run's work is done; it is a bad argument (exit 2). Why remove the stale outputs: a
    rerun that writes fewer of them (demo --no-video, a run that fails) must not leave
    the old run's files beside the new ones, as if they were its own."""
    if out.exists() and not out.is_dir():
        print(f"beltgrip {verb}: --out {out}: is a file, not a folder", file=sys.stderr)
        return False
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".beltgrip-write-check-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        for name in stale:
            (out / name).unlink(missing_ok=True)
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        print(f"beltgrip {verb}: --out {out}: cannot write there ({why})", file=sys.stderr)
        return False
    return True

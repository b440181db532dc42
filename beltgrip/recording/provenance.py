"""Where a recording came from: the `beltgrip` metadata record's configuration texts,
the project version and the git revision; the record names both ends of a file use."""

from __future__ import annotations

import subprocess
from datetime import UTC, datetime
from pathlib import Path

META_START = "beltgrip"
META_STOP = "beltgrip.stop"
FORMAT_VERSION = "1"


def project_version() -> str:
    try:
        from importlib.metadata import version

        return version("beltgrip")
    except Exception:
        return "unknown"


def git_revision(repo: Path | None = None) -> str:
    """`git rev-parse HEAD` (+ `-dirty` when tracked files changed), or `unknown`."""
    from beltgrip.hand import REPO_ROOT

    cwd = repo or REPO_ROOT
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5
        )
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def provenance(
    pipeline_file: Path | None = None, hand_file: Path | None = None, namespace: str = ""
) -> dict[str, str]:
    """The `beltgrip` metadata record's configuration part (texts, not just paths, so a
    recording stays interpretable after the files change)."""
    from beltgrip.hand import DEFAULT_HAND_FILE

    hand_path = hand_file or DEFAULT_HAND_FILE

    def text(p: Path | None) -> str:
        if p is None:
            return ""
        try:
            return Path(p).read_text()
        except OSError as exc:
            return f"<unreadable: {exc}>"

    return {
        "format_version": FORMAT_VERSION,
        "project_version": project_version(),
        "git_revision": git_revision(),
        "pipeline_file": str(pipeline_file or ""),
        "pipeline_toml": text(pipeline_file),
        "hand_file": str(hand_path),
        "hand_toml": text(hand_path),
        "namespace": namespace,
    }


def wall_time_iso(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).isoformat()

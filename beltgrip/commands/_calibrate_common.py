"""What the `beltgrip calibrate` parts share: which calibration file they write."""

from __future__ import annotations

from pathlib import Path

from beltgrip.hand import ConfigError, expand_path


def calibration_file(file: str | None, pipeline_file: Path | None) -> Path:
    """--file if given (relative to the current folder), else the pipeline's `calibration`;
    ConfigError when neither names one."""
    if file:
        return expand_path(file, Path.cwd())
    if pipeline_file is not None:
        from beltgrip.pipeline import load_pipeline

        p = load_pipeline(pipeline_file).calibration_path()
        if p is not None:
            return p
        raise ConfigError(
            f'{pipeline_file} names no calibration file (calibration = "PATH"): set it, or'
            " pass --file"
        )
    raise ConfigError("no calibration file: pass --pipeline (with its calibration) or --file")

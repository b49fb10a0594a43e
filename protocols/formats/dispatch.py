"""One entry point per direction: `read_recording` and `write_recording` choose the format by suffix."""

from __future__ import annotations

import inspect
import os
from pathlib import Path
from typing import Any

from .csvfile import read_csv, write_csv
from ..errors import RecordingError
from .mcap_read import read_mcap
from .mcap_write import write_mcap
from .parquetfile import read_parquet, write_parquet
from ..recording import Recording

__all__ = ["read_recording", "write_recording", "READERS", "WRITERS"]

READERS = {".csv": read_csv, ".parquet": read_parquet, ".mcap": read_mcap}
WRITERS = {".csv": write_csv, ".parquet": write_parquet, ".mcap": write_mcap}


def _suffix(path: Path) -> str:
    if path.is_dir() and any(path.glob("*.mcap")):
        return ".mcap"  # a rosbag2 folder with MCAP storage
    return path.suffix.lower()


def read_recording(path: str | os.PathLike, **options: Any) -> Recording:
    """Read a recording with the reader its suffix names (.csv, .parquet, .mcap or a rosbag2 folder).

    Options that are None are ignored; an option the reader does not take is an error.
    """
    path = Path(path)
    suffix = _suffix(path)
    if suffix not in READERS:
        raise RecordingError(f"{path}: unsupported recording format {suffix or '(no suffix)'!r}; "
                             f"expected one of {', '.join(READERS)}")
    reader = READERS[suffix]
    given = {k: v for k, v in options.items() if v is not None}
    accepted = inspect.signature(reader).parameters
    extra = sorted(k for k in given if k not in accepted)
    if extra:
        raise RecordingError(f"{path}: option(s) {', '.join(extra)} do not apply to {suffix} files")
    return reader(path, **given)


def write_recording(recording: Recording, path: str | os.PathLike, **options: Any) -> Path:
    """Write a recording with the writer its suffix names (.csv, .parquet or .mcap)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITERS:
        raise RecordingError(f"{path}: unsupported output format {suffix or '(no suffix)'!r}; expected one of {', '.join(WRITERS)}")
    writer = WRITERS[suffix]
    accepted = inspect.signature(writer).parameters
    extra = sorted(k for k, v in options.items() if v is not None and k not in accepted)
    if extra:
        raise RecordingError(f"{path}: option(s) {', '.join(extra)} do not apply to {suffix} files")
    return writer(recording, path, **{k: v for k, v in options.items() if v is not None})

"""Parquet recordings (pyarrow): the CSV columns, one row per sample, metadata in a sidecar JSON.

A time range (`start`, `end`, s) is pushed down to pyarrow as a row filter, so
only the row groups that overlap it are read.
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from .csvfile import frame_to_recording, write_table
from ..errors import RecordingError
from ..jsonutil import read_sidecar
from ..recording import Recording

__all__ = ["read_parquet", "write_parquet"]


def read_parquet(path: str | os.PathLike, *, columns: dict[str, str] | None = None, force_sign: float | None = None,
                 start: float | None = None, end: float | None = None, units: dict[str, str] | None = None) -> Recording:
    """Read a Parquet recording and its sidecar JSON (see `read_csv` for the columns)."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    tcol = (columns or {}).get("t", "t")
    filters = [(tcol, ">=", float(start))] if start is not None else []
    filters += [(tcol, "<=", float(end))] if end is not None else []
    try:
        frame = pd.read_parquet(path, engine="pyarrow", filters=filters or None)
    except Exception as exc:  # pyarrow raises ArrowInvalid/OSError and friends for corrupt files
        raise RecordingError(f"{path}: not a readable Parquet file ({str(exc).splitlines()[0]})") from None
    return frame_to_recording(frame, read_sidecar(path), str(path), columns=columns, force_sign=force_sign,
                              ranged=start is not None, units=units)


def write_parquet(recording: Recording, path: str | os.PathLike, *, force: bool = False) -> Path:
    """Write `recording` as Parquet plus sidecar JSON (atomically; no overwrite unless `force`)."""
    return write_table(recording, path, lambda frame, tmp: frame.to_parquet(
        tmp, engine="pyarrow", index=False, row_group_size=65536), force=force)

"""Parquet recordings (pyarrow): the CSV columns, one row per sample, metadata in a sidecar JSON.

A time range (`start`, `end`, s) is pushed down to pyarrow as a row filter, so
only the row groups that overlap it are read.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd

from .atomic import atomic_path, check_writable
from .csvfile import frame_to_recording, recording_to_frame
from .errors import RecordingError
from .jsonutil import read_sidecar, sidecar_path, to_jsonable
from .recording import Recording

__all__ = ["read_parquet", "write_parquet"]


def read_parquet(path: str | os.PathLike, *, columns: dict[str, str] | None = None, force_sign: float | None = None,
                 start: float | None = None, end: float | None = None) -> Recording:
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
                              ranged=start is not None)


def write_parquet(recording: Recording, path: str | os.PathLike, *, force: bool = False) -> Path:
    """Write `recording` as Parquet plus sidecar JSON (atomically; no overwrite unless `force`)."""
    path = Path(path)
    side = sidecar_path(path)
    check_writable(side, force=force)
    meta = {k: v for k, v in recording.metadata.items() if k != "source"}
    meta["force_sign"] = 1.0
    with atomic_path(path, force=force) as tmp, atomic_path(side, force=force) as tmp_side:
        recording_to_frame(recording).to_parquet(tmp, engine="pyarrow", index=False, row_group_size=65536)
        tmp_side.write_text(json.dumps(to_jsonable(meta), indent=2), encoding="utf-8")
    return path

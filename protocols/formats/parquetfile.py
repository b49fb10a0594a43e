"""Parquet recordings (pyarrow): the CSV columns, one row per sample, metadata in a sidecar JSON.

A time range (`start`, `end`, s) is pushed down to pyarrow as a row filter, so
only the row groups that overlap it are read.
"""

from __future__ import annotations

import os
from pathlib import Path


from .csvfile import compact_frame, frame_to_recording, write_table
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
    try:
        import pyarrow.parquet as pq

        # batch by batch into the finished columns (whole-file reads are preallocated at the row count the
        # footer gives), the file read through a 1 MiB buffer rather than all at once: pd.read_parquet
        # peaked at 4.8 times a 10-minute record's arrays
        pf = pq.ParquetFile(path, pre_buffer=False, buffer_size=1 << 20)
        ranged = start is not None or end is not None
        batches = (b.to_pandas() for b in pf.iter_batches(batch_size=65536, use_threads=False))
        frame = compact_frame(batches, None if ranged else pf.metadata.num_rows, str(path), tcol=tcol,
                              phase_col=(columns or {}).get("phase", "phase"), start=start, end=end)
        del batches, pf
    except RecordingError:
        raise
    except Exception as exc:  # pyarrow raises ArrowInvalid/OSError and friends for corrupt files
        raise RecordingError(f"{path}: not a readable Parquet file ({str(exc).splitlines()[0]})") from None
    return frame_to_recording(frame, read_sidecar(path), str(path), columns=columns, force_sign=force_sign,
                              ranged=start is not None, units=units)


def write_parquet(recording: Recording, path: str | os.PathLike, *, force: bool = False) -> Path:
    """Write `recording` as Parquet plus sidecar JSON (atomically; no overwrite unless `force`)."""
    return write_table(recording, path, lambda frame, tmp: frame.to_parquet(
        tmp, engine="pyarrow", index=False, row_group_size=65536), force=force)

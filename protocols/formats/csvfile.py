"""CSV recordings: one row per sample, metadata in a sidecar JSON.

Columns ``t``, the position ``x`` (``x, y`` in the plane, ``x, y, z`` in
space) and the force ``fx`` (``fx, fy``; ``fx, fy, fz``), s, m, N (or a joint's
angle, rad, and torque, N m, with ``--units position=rad,force=N*m``); optional
``x_cmd, y_cmd, z_cmd`` (m, as many as the position has), ``q1, q2, ...``
(rad), ``epoch`` (-1 or empty outside epochs) and ``phase`` (baseline, ramp,
hold, return, rest). Other column names are mapped
with ``columns={"t": "time_s", "x": "Right_HandX", ...}``. Values are taken to
be SI; the reader records that assumption in ``metadata["units"]``.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..atomic import atomic_path, check_writable
from ..epochs import drop_leading_partial, drop_trailing_partial
from ..errors import RecordingError, plain
from ..jsonutil import read_sidecar, sidecar_path, to_jsonable
from ..recording import Recording
from . import units as _units

__all__ = ["read_csv", "write_csv", "parse_columns", "time_range", "compact_frame", "dof_of", "REQUIRED_COLUMNS",
           "OPTIONAL_COLUMNS", "POSITION_COLUMNS", "FORCE_COLUMNS", "COMMAND_COLUMNS"]

REQUIRED_COLUMNS = ("t", "x", "fx")
#: The position, force and command columns of each degree of freedom, in order (a recording has the first d).
POSITION_COLUMNS, FORCE_COLUMNS, COMMAND_COLUMNS = ("x", "y", "z"), ("fx", "fy", "fz"), ("x_cmd", "y_cmd", "z_cmd")
OPTIONAL_COLUMNS = ("y", "z", "fy", "fz", *COMMAND_COLUMNS, "epoch", "phase")


def parse_columns(spec: str | None) -> dict[str, str]:
    """Parse ``"t=time_s,x=Right_HandX"`` into ``{"t": "time_s", "x": "Right_HandX"}``."""
    if not spec:
        return {}
    mapping = {}
    for item in spec.split(","):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise RecordingError(
                f"invalid value for the 'columns' parameter: expected name=column pairs "
                f"separated by commas, but got {item!r}"
            )
        mapping[key] = value
    return mapping


def frame_to_recording(frame: pd.DataFrame, meta: dict[str, Any], source: str, *,
                       columns: dict[str, str] | None = None, force_sign: float | None = None,
                       ranged: bool = False, units: dict[str, str] | None = None,
                       declared_units: dict[str, str] | None = None) -> Recording:
    """Build a Recording from a per-sample table (shared by the tabular readers).

    `units` (the user's) and `declared_units` (the format's; default: the sidecar's ``units``) give the
    table's units, which are converted to SI (see `protocols.formats.units`). With `ranged` (a time range
    was read), an epoch cut into at the start is relabelled rest.
    """
    columns = dict(columns or {})
    unknown = set(columns) - set(REQUIRED_COLUMNS) - set(OPTIONAL_COLUMNS) - {c for c in columns if re.fullmatch(r"q\d+", c)}
    if unknown:
        raise RecordingError(f"{source}: unknown target name(s) in the column mapping: {', '.join(sorted(unknown))}")
    rename = {file_col: ours for ours, file_col in columns.items()}
    missing_mapped = [c for c in rename if c not in frame.columns]
    if missing_mapped:
        raise RecordingError(f"{source}: mapped column(s) {', '.join(missing_mapped)} not in the file; it has {', '.join(map(str, frame.columns))}")
    frame = frame.rename(columns=rename)
    d = dof_of(frame.columns, source)
    pos_cols, force_cols, cmd_cols = list(POSITION_COLUMNS[:d]), list(FORCE_COLUMNS[:d]), list(COMMAND_COLUMNS[:d])
    numeric = [c for c in frame.columns if c in ("t", *POSITION_COLUMNS, *FORCE_COLUMNS, *COMMAND_COLUMNS)
               or re.fullmatch(r"q\d+", str(c))]
    for c in numeric:
        if not pd.api.types.is_numeric_dtype(frame[c]):
            values = pd.to_numeric(frame[c], errors="coerce")
            bad = values.isna() & frame[c].notna()
            if bad.any():
                i = int(np.flatnonzero(bad.to_numpy())[0])
                raise RecordingError(f"{source}: column '{c}' is not numeric: row {i} is {plain(frame[c].iloc[i])}")
            frame[c] = values
    meta = dict(meta)
    if declared_units is None:
        declared_units = _units.declared_units(meta.get("units"), source)
    resolved = _units.resolve_units(units, declared_units, source)
    coordinates = _units.coordinates_of(resolved, source)
    for quantity, cols in (("time", ["t"]), ("position", [*POSITION_COLUMNS, *COMMAND_COLUMNS]), ("force", list(FORCE_COLUMNS)),
                           ("angle", [c for c in frame.columns if re.fullmatch(r"q\d+", str(c))])):
        factor = _units.scale(resolved, quantity)
        for c in cols:
            if c in frame.columns and factor != 1.0:
                frame[c] = frame[c].astype(float) * factor
    _units.warn_if_mm(frame[pos_cols].to_numpy(float), resolved, source)
    sign = force_sign if force_sign is not None else meta.get("force_sign", 1.0)
    if sign not in (1, -1, 1.0, -1.0):
        raise RecordingError(f"{source}: invalid force_sign {plain(sign)}; expected 1 or -1")
    meta["force_sign"] = float(sign)
    meta["units"] = _units.si_units(coordinates)
    meta["coordinates"] = coordinates
    meta["units_in_file"] = _units.in_file(resolved)
    meta["source"] = source
    qcols = sorted((c for c in frame.columns if re.fullmatch(r"q\d+", str(c))), key=lambda c: int(str(c)[1:]))
    commanded = _stacked(frame, cmd_cols) if set(cmd_cols) <= set(frame.columns) else None
    epoch = None
    if "epoch" in frame.columns:
        ep = pd.to_numeric(frame["epoch"], errors="coerce")
        bad = ep.isna() & frame["epoch"].notna()
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise RecordingError(f"{source}: column 'epoch' must be integers, but row {i} is {plain(frame['epoch'].iloc[i])}")
        epoch = ep.fillna(-1).to_numpy(np.int64)
    phase = None
    if "phase" in frame.columns:  # an empty cell is rest (the column may even be all empty, hence float)
        phase = _labels_of(frame["phase"])
    if ranged and phase is not None:
        phase, epoch = drop_leading_partial(phase, epoch)
    if phase is not None:
        phase, epoch = drop_trailing_partial(phase, epoch, source=source, t=frame["t"].to_numpy(float))
    force = _stacked(frame, force_cols)
    arrays = {"t": _stacked(frame, ["t"])[:, 0].copy(), "position": _stacked(frame, pos_cols),
              "force": force if float(sign) == 1.0 else -force, "commanded": commanded,
              "joint_angles": _stacked(frame, qcols) if qcols else None, "epoch": epoch, "phase": phase}
    for a in arrays.values():  # owned and frozen: the Recording keeps them without another copy
        if a is not None:
            a.setflags(write=False)
    try:
        return Recording(**arrays, metadata=meta)
    except RecordingError as exc:
        raise RecordingError(f"{source}: {exc}") from None


def _stacked(frame: pd.DataFrame, names: list[str]) -> np.ndarray:
    """The columns `names` as one C-ordered float64 array (n, len(names)) that owns its data (pandas'
    to_numpy of several columns is a transposed view, which the Recording would copy once more)."""
    out = np.empty((len(frame), len(names)), dtype=np.float64)
    for j, name in enumerate(names):
        out[:, j] = frame[name].to_numpy(float)
    return out


def _labels_of(column: pd.Series) -> np.ndarray:
    """A phase column as a numpy string array, empty cells 'rest': through its categories when it has them (a
    code per sample, not a Python string per sample)."""
    if not isinstance(column.dtype, pd.CategoricalDtype):
        if pd.api.types.is_numeric_dtype(column) and column.isna().all():  # an all-empty column
            return np.full(len(column), "rest")
        column = column.astype(str).where(column.notna()).astype("category")
    cat = column.array
    names = np.array([str(c) for c in cat.categories] + ["rest"])
    codes = np.asarray(cat.codes)
    return names[np.where(codes < 0, len(names) - 1, codes)]


def dof_of(names, source: str) -> int:
    """The degrees of freedom of a table with these column names: x (1), x, y (2) or x, y, z (3), each with
    its force column; a missing one is named (the error of a table with no force is the old one)."""
    names = set(map(str, names))
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    d = 1 + ("y" in names) + ("y" in names and "z" in names)
    if "z" in names and "y" not in names:
        raise RecordingError(f"{source}: a z column without y; a 3-D recording has x, y and z")
    missing += [c for c in FORCE_COLUMNS[1:d] if c not in names]
    extra = [f for f, x in zip(FORCE_COLUMNS[1:], POSITION_COLUMNS[1:]) if f in names and x not in names]
    if missing:
        raise RecordingError(
            f"{source}: missing required column(s) {', '.join(missing)}; expected t, {', '.join(POSITION_COLUMNS[:d])}, "
            f"{', '.join(FORCE_COLUMNS[:d])} (map others with --columns t=...,x=...), found {', '.join(sorted(names))}")
    if extra:
        raise RecordingError(f"{source}: force column(s) {', '.join(extra)} without their position column(s); "
                             f"found {', '.join(sorted(names))}")
    return d


def time_range(frame: pd.DataFrame, start: float | None, end: float | None) -> pd.DataFrame:
    """The rows with start <= t <= end (either bound optional), renumbered from 0; `frame` itself when no
    bound is given (no copy)."""
    if start is None and end is None:
        return frame
    keep = np.ones(len(frame), bool)
    if start is not None:
        keep &= frame["t"].to_numpy() >= start
    if end is not None:
        keep &= frame["t"].to_numpy() <= end
    return frame[keep].reset_index(drop=True)


def read_csv(path: str | os.PathLike, *, columns: dict[str, str] | None = None,
             force_sign: float | None = None, start: float | None = None, end: float | None = None,
             units: dict[str, str] | None = None) -> Recording:
    """Read a CSV recording and its sidecar JSON.

    Parameters
    ----------
    path : path-like
        The CSV file.
    columns : dict, optional
        Map of our column names to the file's, e.g. ``{"t": "time_s"}``.
    force_sign : {1, -1}, optional
        -1 for a sensor that reports the force on the hand rather than by it.
        Default: the sidecar's ``force_sign``, else 1.
    start, end : float, optional
        Keep only samples with start <= t <= end, s. The file is read in blocks,
        so memory holds the kept rows, not the whole file.
    units : dict, optional
        The file's units, e.g. ``{"position": "mm"}`` (see `protocols.formats.units`); default: the
        sidecar's ``units``, else SI.

    Raises
    ------
    RecordingError
        If the file cannot be parsed or a required column is missing or bad.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    tcol = (columns or {}).get("t", "t")
    try:
        frame = _read_compact(path, tcol, (columns or {}).get("phase", "phase"), start, end)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{path}: not a readable CSV file ({str(exc).splitlines()[0]})") from None
    return frame_to_recording(frame, read_sidecar(path), str(path), columns=columns, force_sign=force_sign,
                              ranged=start is not None, units=units)


#: Rows parsed at a time: the reader's memory is the finished columns plus one block's table.
_BLOCK_ROWS = 50_000


def _count_rows(path: Path) -> int:
    """An upper bound on the data rows: the lines after the header, counted 1 MiB at a time (exact for a file
    without blank lines or quoted newlines)."""
    n, last = 0, b"\n"
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            n, last = n + block.count(b"\n"), block[-1:]
    return max(n - (1 if last == b"\n" else 0), 0)


class _Column:
    """One column filled block by block: a preallocated float64 array while the blocks are numeric, else
    pieces joined at the end (a text column, or a numeric one a damaged block turned to text)."""

    def __init__(self, capacity: int | None):
        self.capacity, self.n, self.buffer, self.pieces = capacity, 0, None, None

    def add(self, piece: np.ndarray) -> None:
        if self.pieces is None and piece.dtype.kind in "fiu" and self.capacity is not None:
            if self.buffer is None:
                self.buffer = np.empty(self.capacity, dtype=np.float64)
            if self.n + piece.size <= self.buffer.size:
                self.buffer[self.n : self.n + piece.size] = piece
                self.n += piece.size
                return
        if self.pieces is None:  # from here on, pieces
            self.pieces = [] if self.buffer is None else [self.buffer[: self.n]]
            self.buffer = None
        self.pieces.append(piece)

    def finish(self) -> np.ndarray:
        if self.pieces is None:
            if self.buffer is None:
                return np.empty(0)
            if self.n < self.buffer.size:  # blank lines or quoted newlines: shrink in place, no copy
                self.buffer.resize(self.n, refcheck=False)
            return self.buffer
        out = np.concatenate(self.pieces) if len(self.pieces) > 1 else np.asarray(self.pieces[0])
        self.pieces = None
        return out


def _read_compact(path: Path, tcol: str, phase_col: str, start: float | None, end: float | None) -> pd.DataFrame:
    """The CSV as a table of plain numpy columns (the phase labels categorical), read in blocks. pandas' own
    whole-file parse peaked at 2.6 times the finished table; here each block's values go straight into
    columns preallocated at the file's line count (a whole-file read), so the peak is the finished table plus
    one block."""
    capacity = _count_rows(path) if start is None and end is None else None
    return compact_frame(pd.read_csv(path, chunksize=_BLOCK_ROWS), capacity, str(path), tcol=tcol,
                         phase_col=phase_col, start=start, end=end)


def compact_frame(blocks, capacity: int | None, source: str, *, tcol: str = "t", phase_col: str = "phase",
                  start: float | None = None, end: float | None = None) -> pd.DataFrame:
    """One table from per-sample `blocks` (DataFrames, in order): numeric columns filled into arrays of
    `capacity` rows (None: unknown, joined at the end), text columns as object arrays, the phase column
    categorical; with `start`/`end`, only the rows with start <= t <= end (and those whose t is not a
    number, for the checks that follow to name). Shared by the CSV and Parquet readers."""
    cols: dict[str, _Column] = {}
    phases: list = []
    for block in blocks:
        if start is not None or end is not None:
            if tcol not in block.columns:
                raise RecordingError(f"{source}: missing required column(s) {tcol}; cannot select a time range")
            tt = pd.to_numeric(block[tcol], errors="coerce")
            keep = (tt >= start if start is not None else True) & (tt <= end if end is not None else True)
            block = block[keep | tt.isna()]
        names = [n for n in block.columns if n != phase_col]
        if (cols or phases) and (names != list(cols) or (phase_col in block.columns) != bool(phases)):
            raise RecordingError(f"{source}: not a readable table (the columns change within the file)")
        for name in names:
            col = block[name]
            numeric = pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col)
            cols.setdefault(name, _Column(capacity)).add(col.to_numpy() if numeric else col.to_numpy(dtype=object))
        if phase_col in block.columns:
            phases.append(pd.Categorical(block[phase_col].astype("string")))
    if not cols and not phases:
        raise pd.errors.EmptyDataError("No columns to parse from file")
    data = {name: col.finish() for name, col in cols.items()}
    if phases:
        data[phase_col] = pd.api.types.union_categoricals(phases) if len(phases) > 1 else phases[0]
    return pd.DataFrame(data, copy=False)


def recording_to_frame(recording: Recording) -> pd.DataFrame:
    """The per-sample table of a Recording, in the file columns."""
    d = recording.dof
    data: dict[str, Any] = {"t": recording.t}
    data.update({c: recording.position[:, k] for k, c in enumerate(POSITION_COLUMNS[:d])})
    data.update({c: recording.force[:, k] for k, c in enumerate(FORCE_COLUMNS[:d])})
    if recording.commanded is not None:
        data.update({c: recording.commanded[:, k] for k, c in enumerate(COMMAND_COLUMNS[:d])})
    if recording.joint_angles is not None:
        for j in range(recording.joint_angles.shape[1]):
            data[f"q{j + 1}"] = recording.joint_angles[:, j]
    if recording.epoch is not None:
        data["epoch"] = recording.epoch
    if recording.phase is not None:
        data["phase"] = recording.phase
    return pd.DataFrame(data)


def write_table(recording: Recording, path: str | os.PathLike, save, *, force: bool = False) -> Path:
    """Write the per-sample table with ``save(frame, tmp_path)`` and the metadata as a sidecar JSON.

    Both files are written atomically and neither is overwritten unless `force`.
    Forces are written with the springlike sign (force_sign 1).
    """
    path = Path(path)
    side = sidecar_path(path)
    check_writable(side, force=force)
    meta = {k: v for k, v in recording.metadata.items() if k != "source"}
    meta["force_sign"] = 1.0
    with atomic_path(path, force=force) as tmp, atomic_path(side, force=force) as tmp_side:
        save(recording_to_frame(recording), tmp)
        tmp_side.write_text(json.dumps(to_jsonable(meta), indent=2), encoding="utf-8")
    return path


def write_csv(recording: Recording, path: str | os.PathLike, *, force: bool = False) -> Path:
    """Write `recording` as CSV plus sidecar JSON (atomically; no overwrite unless `force`)."""
    return write_table(recording, path, lambda frame, tmp: frame.to_csv(tmp, index=False, float_format="%.10g"),
                       force=force)

"""C3D (read and written with ezc3d): motion capture and KINARM trials.

Channels are named in ``columns`` (``--columns``): ``x=Right_HandX`` names an
analog channel, ``x=HAND:x`` one coordinate (x, y or z) of a marker. Trailing
underscores, with which KINARM pads its labels (``Right_FS_ForceX___``), are
ignored. Without a mapping, a file with KINARM's channels is read by
`kinarm.kinarm_columns` (``arm="right"`` or ``"left"``).

- Units come from the file: ``POINT:UNITS`` for markers (``mm`` becomes m) and
  ``ANALOG:UNITS`` per channel (N, m, mm, rad, deg); `units` overrides them,
  with a warning where they disagree. The units found go into
  ``metadata["units_in_file"]``.
- Time is ``first_frame / rate + i / rate``. When marker and analog rates
  differ, everything is resampled (linearly) onto the instants of the force's
  channels.
- Events (``EVENT:LABELS``/``EVENT:TIMES``, or KINARM's ``EVENTS`` group) are
  kept in ``metadata["events"]`` as [label, time in s].
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import warnings
from pathlib import Path
import numpy as np
import pandas as pd

from ..atomic import atomic_path, check_writable
from ..errors import RecordingError, TruncatedFileWarning
from ..jsonutil import read_sidecar, sidecar_path, to_jsonable
from ..recording import Recording
from . import units as _units
from .csvfile import REQUIRED_COLUMNS, frame_to_recording, time_range

__all__ = ["read_c3d_channels", "write_c3d", "open_c3d", "c3d_frame", "events", "label", "parameter", "KINARM_UNITS",
           "MAX_C3D_FRAMES"]

#: ANALOG:UNITS strings and the quantity they measure.
_ANALOG_UNITS = {"N": ("force", "N"), "m": ("position", "m"), "mm": ("position", "mm"), "cm": ("position", "cm"),
                 "rad": ("angle", "rad"), "deg": ("angle", "deg"), "kN": ("force", "kN")}
#: The units KINARM's channels carry (Dexterit-E exports SI).
KINARM_UNITS = {"time": "s", "position": "m", "force": "N", "angle": "rad"}
_QUANTITY = {"t": "time", "x": "position", "y": "position", "x_cmd": "position", "y_cmd": "position",
             "fx": "force", "fy": "force"}


def label(s: str) -> str:
    """A C3D label without KINARM's underscore padding and blanks."""
    return str(s).strip().rstrip("_").strip()


_label = label


def open_c3d(path: str | os.PathLike, source: str | None = None):
    """The ezc3d object of a file, or one clear line; a truncated file keeps its complete frames, with a warning.

    ezc3d reads a cut file without complaint: it shortens the frame count to what it could read, or it
    reads past the end (zeros or garbage for the missing frames). So the frame count is checked twice:
    against the file's size (the data start at block ``POINT:DATA_START`` of 512 bytes, and a frame
    takes 4 bytes per marker coordinate and residual and per analog sample in float format, 2 in
    integer format), and against the last-frame word of the 512-byte header (words 4-5) when it holds
    the count (fewer than 65535 frames).
    """
    source = source or str(path)
    c, repaired = _open_lenient(Path(path), source)
    if repaired:
        c.springlike_repaired = repaired  # noqa: B010 - read by the KINARM reader into the metadata
    with open(path, "rb") as f:
        header = f.read(512)
        f.seek(max(header[0] - 1, 0) * 512 + 3 if header else 0)
        processor = f.read(1)  # 84 Intel, 85 DEC (both little-endian words), 86 MIPS (big-endian)
    _trim_truncated(c, Path(path).stat().st_size, header, processor == b"\x56", source)
    return c


#: ezc3d's refusal of a parameter of another type than it reads, e.g. "OFFSET parameter is not an INT".
_TYPE_REFUSAL = re.compile(r"(\w+) parameter is not an? (INT|FLOAT)")
#: The groups ezc3d reads its typed parameters from.
_READ_GROUPS = ("ANALOG", "POINT")


def _open_lenient(path: Path, source: str):
    """(ezc3d object, ['GROUP:NAME stored as float', ...]): a file ezc3d refuses because a parameter it reads
    has another numeric type (Dexterit-E writes ANALOG:OFFSET as floats) is opened from a copy whose
    parameter section has that parameter converted (`c3d_params.retype`); the user's file is not touched."""
    import ezc3d

    from .c3d_params import retype

    data, repaired = None, []
    target = path
    with tempfile.TemporaryDirectory(prefix="springlike-c3d-") as tmp:
        for _ in range(8):  # one parameter per refusal; a file has only a few that ezc3d reads typed
            try:
                return ezc3d.c3d(str(target)), repaired
            except (RuntimeError, ValueError, IndexError, OSError, MemoryError) as exc:
                text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                found = _TYPE_REFUSAL.search(text)
                if found is None:
                    raise RecordingError(f"{source}: not a readable C3D file ({text})") from None
            name, want = found.group(1), {"INT": 2, "FLOAT": 4}[found.group(2)]
            if data is None:
                data = path.read_bytes()
            for group in _READ_GROUPS:
                try:
                    fixed = retype(data, group, name, want, source)
                except RecordingError:
                    continue
                if fixed != data:
                    data = fixed
                    repaired.append(f"{group}:{name} stored as {'float' if want == 2 else 'an integer'}, read as "
                                    f"{'int16' if want == 2 else 'float'}")
                    break
            else:
                raise RecordingError(f"{source}: not a readable C3D file (its {name} parameter has a type that "
                                     "cannot be converted)")
            target = Path(tmp) / "repaired.c3d"
            target.write_bytes(data)
    raise RecordingError(f"{source}: not a readable C3D file (too many parameters of unexpected types)")


def _trim_truncated(c, size: int, header: bytes, big_endian: bool, source: str) -> None:
    head_p, head_a = c["header"]["points"], c["header"]["analogs"]
    frames = int(head_p["last_frame"]) - int(head_p["first_frame"]) + 1
    start = _param(c, "POINT", "DATA_START")
    scale = _param(c, "POINT", "SCALE")
    if start is None or frames <= 0 or len(header) < 12:
        return
    word = 4 if scale is None or float(np.asarray(scale).ravel()[0]) < 0 else 2
    p_rate, a_rate = float(head_p["frame_rate"] or 0), float(head_a["frame_rate"] or 0)
    ratio = int(round(a_rate / p_rate)) if p_rate > 0 and a_rate > 0 else 0
    frame_bytes = word * (4 * int(head_p["size"]) + ratio * int(head_a["size"]))
    if frame_bytes <= 0:
        return
    held = (size - (int(np.asarray(start).ravel()[0]) - 1) * 512) // frame_bytes
    first_w, last_w = np.frombuffer(header[6:10], ">u2" if big_endian else "<u2").astype(int)
    declared = last_w - first_w + 1 if 0 < last_w < 65535 else frames
    total = max(frames, declared)
    keep = min(frames, held)
    if keep >= total:
        return
    if keep < 2:
        raise RecordingError(f"{source}: truncated C3D file: it ends before its second frame of data")
    warnings.warn(f"{source}: truncated C3D file ({size} bytes): kept its first {keep} of {total} frames",
                  TruncatedFileWarning, stacklevel=3)
    c["data"]["points"] = np.asarray(c["data"]["points"])[:, :, :keep]
    c["data"]["analogs"] = np.asarray(c["data"]["analogs"])[:, :, : keep * ratio]


def parameter(c, group: str, name: str, default=None):
    """GROUP:NAME's value of an ezc3d object, or `default`."""
    try:
        return c["parameters"][group][name]["value"]
    except KeyError:
        return default


_param = parameter


def events(c) -> list[tuple[str, float]]:
    """[(label, time s)] of the file's events, from EVENT or KINARM's EVENTS group, in time order."""
    out = []
    for group in ("EVENT", "EVENTS"):
        labels, times = _param(c, group, "LABELS"), _param(c, group, "TIMES")
        if labels is None or times is None or len(labels) == 0:
            continue
        times = np.asarray(times, float)
        sec = times[0] * 60.0 + times[1] if times.ndim == 2 and times.shape[0] == 2 else times.ravel()
        out += [(_label(lab), float(t)) for lab, t in zip(labels, sec)]
        break
    return sorted(out, key=lambda e: e[1])


def c3d_frame(c, source: str, columns: dict[str, str]) -> tuple[pd.DataFrame, dict[str, str]]:
    """The mapped channels as a table on the force's instants, and the units the file declares for them."""
    analog_labels = [_label(s) for s in (_param(c, "ANALOG", "LABELS") or [])]
    point_labels = [_label(s) for s in (_param(c, "POINT", "LABELS") or [])]
    analog_units = list(_param(c, "ANALOG", "UNITS") or [])
    point_units = (_param(c, "POINT", "UNITS") or ["mm"])
    point_unit = str(point_units[0]).strip() if len(point_units) else "mm"
    a_rate = float(c["header"]["analogs"]["frame_rate"] or 0.0)
    p_rate = float(c["header"]["points"]["frame_rate"] or 0.0)
    first = int(c["header"]["points"]["first_frame"])
    analogs = np.asarray(c["data"]["analogs"], float)
    points = np.asarray(c["data"]["points"], float)
    signals: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    declared: dict[str, str] = {}
    for ours, name in columns.items():
        if ours == "t":
            raise RecordingError(f"{source}: a C3D file's time comes from its rates; do not map 't'")
        # MARKER:x, where the marker's label may hold colons itself (Vicon's Subject:Marker): the coordinate
        # is what follows the last colon
        marker, sep, coord = name.rpartition(":")
        if sep and _label(name) not in analog_labels:
            if _label(marker) not in point_labels:
                raise RecordingError(f"{source}: no marker {marker!r}; the markers are: {', '.join(point_labels) or 'none'}")
            if coord not in ("x", "y", "z"):
                raise RecordingError(f"{source}: {name!r}: a marker coordinate is x, y or z")
            values = points["xyz".index(coord), point_labels.index(_label(marker)), :]
            times = (first + np.arange(values.size)) / p_rate
            unit = point_unit
        else:
            if _label(name) not in analog_labels:
                raise RecordingError(f"{source}: no analog channel {name!r}; the channels are: "
                                     f"{', '.join(analog_labels) or 'none'}" +
                                     (f"; markers (name them as MARKER:x): {', '.join(point_labels)}" if point_labels else ""))
            k = analog_labels.index(_label(name))
            values = analogs[0, k, :]
            times = first / p_rate + np.arange(values.size) / a_rate if p_rate else np.arange(values.size) / a_rate
            unit = str(analog_units[k]).strip() if k < len(analog_units) else ""
        quantity = _QUANTITY.get(ours, "angle" if ours.startswith("q") else None)
        if quantity is not None and unit:
            known = _ANALOG_UNITS.get(unit, _ANALOG_UNITS.get(unit.lower()))
            if known is not None and known[0] == quantity:
                declared.setdefault(quantity, known[1])
        signals[ours] = (times, values)
    missing = [c_ for c_ in REQUIRED_COLUMNS if c_ != "t" and c_ not in signals]
    if missing:
        raise RecordingError(f"{source}: no channel named for {', '.join(missing)}; map them with --columns "
                             f"(e.g. fx=Right_FS_ForceX, x=HAND:x); the analog channels are: {', '.join(analog_labels) or 'none'}"
                             + (f"; the markers: {', '.join(point_labels)}" if point_labels else ""))
    base_t = signals["fx"][0]
    data = {"t": base_t}
    for ours, (times, values) in signals.items():
        if times.size == base_t.size and np.allclose(times, base_t, rtol=0, atol=1e-9):
            data[ours] = values
        else:  # another rate: resampled onto the force's instants (held at the ends)
            ok = np.isfinite(values)
            if ok.sum() < 2:
                raise RecordingError(f"{source}: channel {columns[ours]!r} has fewer than 2 valid samples")
            data[ours] = np.interp(base_t, times[ok], values[ok])
    return pd.DataFrame(data), declared


def read_c3d_channels(path: str | os.PathLike, *, columns: dict[str, str], force_sign: float | None = None,
                      units: dict[str, str] | None = None, start: float | None = None,
                      end: float | None = None) -> Recording:
    """Read the channels `columns` names from a C3D file (see the module docstring; ``kinarm.read_c3d``,
    which ``read_recording`` uses, reads KINARM trials without a mapping and builds on this)."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    c = open_c3d(path)
    frame, declared = c3d_frame(c, str(path), dict(columns))
    frame = time_range(frame, start, end)
    meta = read_sidecar(path)
    meta["events"] = [list(e) for e in events(c)]
    if getattr(c, "springlike_repaired", None):
        meta["c3d_repaired"] = list(c.springlike_repaired)
    return frame_to_recording(frame, meta, str(path), force_sign=force_sign, units=units, declared_units=declared,
                              ranged=start is not None)


#: The most frames a C3D file's header can count (a 16-bit word); ezc3d silently wrote only these many.
MAX_C3D_FRAMES = 65535


def write_c3d(recording: Recording, path: str | os.PathLike, *, force: bool = False, arm: str = "Right") -> Path:
    """Write `recording` as a KINARM-style C3D (analog channels ``Right_HandX``, ``Right_FS_ForceX``...,
    SI units, no markers) plus a sidecar JSON with the metadata; atomic, no overwrite unless `force`.

    The time base must be uniform: C3D has one rate per kind of channel.
    """
    import ezc3d

    path = Path(path)
    side = sidecar_path(path)
    check_writable(side, force=force)
    dt = np.diff(recording.t)
    if np.ptp(dt) > 1e-6 * dt.mean():
        raise RecordingError(f"{path}: C3D needs a uniform sampling rate; this recording's steps vary "
                             f"from {dt.min():.6g} to {dt.max():.6g} s")
    if recording.dof != 2:
        raise RecordingError(f"{path}: KINARM's C3D layout is planar (x, y), and this recording has "
                             f"{recording.dof} degree(s) of freedom; write it as .csv, .parquet or .mcap")
    if recording.t.size > MAX_C3D_FRAMES:  # ezc3d writes the header's 16-bit frame count and cuts the rest
        raise RecordingError(f"{path}: a C3D file holds at most {MAX_C3D_FRAMES:,} frames (its header's frame "
                             f"count is 16 bits); this recording has {recording.t.size:,} samples: write it as "
                             ".mcap, .parquet or .csv, or split it")
    rate = 1.0 / dt.mean()
    channels = {f"{arm}_HandX": (recording.position[:, 0], "m"), f"{arm}_HandY": (recording.position[:, 1], "m"),
                f"{arm}_FS_ForceX": (recording.force[:, 0], "N"), f"{arm}_FS_ForceY": (recording.force[:, 1], "N")}
    if recording.commanded is not None:
        channels[f"{arm}_HandX_cmd"] = (recording.commanded[:, 0], "m")
        channels[f"{arm}_HandY_cmd"] = (recording.commanded[:, 1], "m")
    if recording.joint_angles is not None:
        for j in range(recording.joint_angles.shape[1]):
            channels[f"{arm}_L{j + 1}Ang"] = (recording.joint_angles[:, j], "rad")
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = ()
    c["parameters"]["ANALOG"]["RATE"]["value"] = [rate]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = tuple(channels)
    c["parameters"]["ANALOG"]["UNITS"]["value"] = [u for _, u in channels.values()]
    c["data"]["points"] = np.zeros((4, 0, recording.t.size))
    c["data"]["analogs"] = np.array([v for v, _ in channels.values()])[None, :, :]
    links = recording.metadata.get("link_lengths_m")
    if links is not None and len(links) >= 2:
        c.add_parameter(f"{arm.upper()}_KINARM", "L1_L", [float(links[0])])
        c.add_parameter(f"{arm.upper()}_KINARM", "L2_L", [float(links[1])])
    meta = {k: v for k, v in recording.metadata.items() if k != "source"}
    meta.update(force_sign=1.0, units=_units.si_units(), c3d_start_s=float(recording.t[0]))
    with atomic_path(path, force=force) as tmp, atomic_path(side, force=force) as tmp_side:
        staged = Path(str(tmp) + ".c3d")  # ezc3d appends .c3d to any other suffix
        try:
            c.write(str(staged))
            os.replace(staged, tmp)
        finally:
            staged.unlink(missing_ok=True)
        tmp_side.write_text(json.dumps(to_jsonable(meta), indent=2), encoding="utf-8")
    return path


"""Look before you load: what a recording file holds, described without fitting it (``springlike info``).

`describe(path)` names the format and the library that reads it, the duration and sampling rates, the
channels (CSV/Parquet columns, C3D markers and analog labels, MCAP and bag topics with their types and
message counts, MATLAB variables with their shapes, and for objects their class and fields), the units the
file declares, the perturbation it would be fitted as (the epochs detected, their directions and
amplitudes, or "continuous"), and the ``springlike fit`` command that reads it, the mapping filled in where
it is known (KINARM's channels, a ROS topic per role, a MATLAB nldat's channels).
"""

from __future__ import annotations

import os
import shlex
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RecordingError, SpringlikeError, shown

__all__ = ["FileInfo", "describe"]


@dataclass
class FileInfo:
    """What `describe` found; `to_dict` is ``springlike info --format json``."""

    path: str
    format: str
    library: str
    duration_s: float | None = None
    rates_hz: dict[str, float] = field(default_factory=dict)
    channels: list[dict[str, Any]] = field(default_factory=list)
    units: dict[str, str] = field(default_factory=dict)
    perturbation: dict[str, Any] = field(default_factory=dict)
    fit_options: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    fittable: bool = True  # False: the file is described, but springlike cannot fit it (its notes say why)

    @property
    def fit_command(self) -> str | None:
        if not self.fittable:
            return None
        words = ["springlike", "fit", self.path]
        for k, v in self.fit_options.items():
            words += [f"--{k}"] + ([] if v == "" else [v])
        return " ".join(shlex.quote(w) for w in words)

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "fit_command": self.fit_command}


def describe(path: str | os.PathLike, **reader: Any) -> FileInfo:
    """Describe a recording file (any format `read_recording` takes). Raises RecordingError for a file that
    cannot be read at all; a readable file without a perturbation is described, not refused."""
    from .dispatch import checked_format

    path = Path(path)
    suffix = checked_format(path)
    kind = {".csv": _csv, ".parquet": _parquet, ".mcap": _mcap, ".db3": _bag, ".bag": _bag, "rosbag2 folder": _bag,
            ".c3d": _c3d, ".zip": _zip, ".mat": _mat, ".nwb": _nwb}[suffix]
    info = kind(path)
    _perturbation(info, path, reader)
    return info


def _span(t: np.ndarray) -> tuple[float | None, float | None]:
    t = np.asarray(t, dtype=float)
    t = t[np.isfinite(t)]
    if t.size < 2:
        return None, None
    return float(t[-1] - t[0]), float(1.0 / np.median(np.diff(t)))


def _csv(path: Path) -> FileInfo:
    import pandas as pd

    from ..jsonutil import read_sidecar

    head = pd.read_csv(path, nrows=5)
    info = FileInfo(str(path), "CSV (one row per sample)", "pandas", channels=[
        {"name": str(c), "kind": "column", "dtype": str(head[c].dtype)} for c in head.columns])
    if "t" in head.columns:
        info.duration_s, rate = _span(pd.read_csv(path, usecols=["t"])["t"].to_numpy(float))
        if rate:
            info.rates_hz["samples"] = rate
    meta = read_sidecar(path)
    info.units = dict(meta.get("units") or {})
    if meta:
        info.notes.append(f"sidecar {path.with_suffix('.json').name}: {', '.join(sorted(meta)) or 'empty'}")
    return info


def _parquet(path: Path) -> FileInfo:
    import pyarrow.parquet as pq

    from ..jsonutil import read_sidecar

    pf = pq.ParquetFile(path)
    info = FileInfo(str(path), f"Parquet ({pf.metadata.num_rows:,} rows, {pf.metadata.num_row_groups} row groups)",
                    "pyarrow", channels=[{"name": f.name, "kind": "column", "dtype": str(f.type)}
                                         for f in pf.schema_arrow])
    if "t" in pf.schema_arrow.names:
        info.duration_s, rate = _span(pf.read(columns=["t"]).column("t").to_numpy())
        if rate:
            info.rates_hz["samples"] = rate
    info.units = dict(read_sidecar(path).get("units") or {})
    return info


def _topics(info: FileInfo, table: dict[int, tuple[str, str]], counts: dict[int, int]) -> None:
    from .ros2_cdr import FORCE_TYPE, JOINT_TYPE, POSE_TYPES, STRING_TYPE

    by_topic: dict[tuple[str, str], int] = {}
    for cid, key in table.items():
        by_topic[key] = by_topic.get(key, 0) + int(counts.get(cid, 0))
    for (topic, msgtype), n in sorted(by_topic.items()):
        info.channels.append({"name": topic, "kind": "topic", "type": msgtype, "messages": n})
    roles = {"force-topic": (FORCE_TYPE,), "pose-topic": POSE_TYPES, "joint-topic": (JOINT_TYPE,),
             "phase-topic": (STRING_TYPE,)}
    for option, types in roles.items():
        topics = sorted({t for t, m in by_topic if m in types})
        if len(topics) > 1:  # several of one type: the command must name one
            info.fit_options[option] = topics[0]
            info.notes.append(f"several {' or '.join(types)} topics ({', '.join(topics)}): --{option} names one")


def _mcap(path: Path) -> FileInfo:
    from .mcap_scan import open_index

    idx = open_index(path)
    info = FileInfo(str(path), "MCAP" + (" (indexed)" if idx.indexed else " (no summary: scanned)"),
                    "springlike's MCAP reader (numpy CDR gathers)")
    encodings = sorted({c.message_encoding for c in idx.channels.values()})
    if encodings:
        info.format += f", {'/'.join(encodings)} messages"
    table = {cid: (c.topic, idx.schemas[c.schema_id].name if c.schema_id in idx.schemas else "?")
             for cid, c in idx.channels.items()}
    _topics(info, table, idx.channel_counts or {})
    starts = [ci.message_start_time for ci in idx.chunk_indexes]
    ends = [ci.message_end_time for ci in idx.chunk_indexes]
    if starts:
        info.duration_s = (max(ends) - min(starts)) / 1e9
    force = [cid for cid, (_, m) in table.items() if m.endswith("WrenchStamped")]
    if force and idx.channel_counts and info.duration_s:
        info.rates_hz["force"] = idx.channel_counts.get(force[0], 0) / info.duration_s
    if idx.truncated:
        info.notes.append(f"truncated: {idx.truncated}")
    return info


def _bag(path: Path) -> FileInfo:
    if path.suffix.lower() == ".bag":
        return _ros1(path)
    import sqlite3

    from .rosbag import bag_files

    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            files = sorted(path.glob("*.mcap"))
            if len(files) == 1:
                info = _mcap(files[0])
                info.path, info.format = str(path), "rosbag2 folder (one MCAP file)"
                return info
            raise RecordingError(f"{shown(path)}: not a rosbag2 folder (no metadata.yaml)")
        storage, files, _ = bag_files(path)
        if storage == "mcap":
            info = _mcap(files[0])
            info.path, info.format = str(path), f"rosbag2 folder, MCAP storage ({len(files)} file(s))"
            return info
    else:
        storage, files = "sqlite3", [path]
    info = FileInfo(str(path), f"rosbag2, sqlite3 storage ({len(files)} file(s))", "the standard library's sqlite3")
    table, counts, lo, hi = {}, {}, [], []
    ids: dict[tuple[str, str], int] = {}
    for f in files:
        try:
            conn = sqlite3.connect(f"{f.absolute().as_uri()}?mode=ro&immutable=1", uri=True)
            rows = conn.execute("SELECT topics.name, topics.type, COUNT(messages.id), MIN(messages.timestamp), "
                                "MAX(messages.timestamp) FROM topics LEFT JOIN messages ON messages.topic_id = "
                                "topics.id GROUP BY topics.id").fetchall()
            conn.close()
        except sqlite3.DatabaseError as exc:
            raise RecordingError(f"{shown(f)}: corrupt sqlite3 database ({exc})") from None
        for name, msgtype, n, a, b in rows:
            cid = ids.setdefault((str(name), str(msgtype)), len(ids))
            table[cid] = (str(name), str(msgtype))
            counts[cid] = counts.get(cid, 0) + int(n)
            if a is not None:
                lo.append(a)
                hi.append(b)
    _topics(info, table, counts)
    if lo:
        info.duration_s = (max(hi) - min(lo)) / 1e9
    return info


def _ros1(path: Path) -> FileInfo:
    from .rosbag import _open_any

    reader = _open_any(path)
    try:
        table = {i: (c.topic, c.msgtype) for i, c in enumerate(reader.connections)}
        counts = {i: int(c.msgcount) for i, c in enumerate(reader.connections)}
        duration = (reader.end_time - reader.start_time) / 1e9 if reader.message_count else None
    finally:
        reader.close()
    info = FileInfo(str(path), "ROS 1 bag", "rosbags", duration_s=duration)
    _topics(info, table, counts)
    return info


def _c3d_channels(info: FileInfo, c) -> list[str]:
    from .c3d import label, parameter

    analog = [label(s) for s in (parameter(c, "ANALOG", "LABELS") or [])]
    units = list(parameter(c, "ANALOG", "UNITS") or [])
    points = [label(s) for s in (parameter(c, "POINT", "LABELS") or [])]
    p_units = list(parameter(c, "POINT", "UNITS") or [])
    for k, name in enumerate(analog):
        info.channels.append({"name": name, "kind": "analog", "unit": str(units[k]).strip() if k < len(units) else ""})
    for name in points:
        info.channels.append({"name": name, "kind": "marker", "unit": str(p_units[0]).strip() if p_units else "mm"})
    head = c["header"]
    p_rate, a_rate = float(head["points"]["frame_rate"] or 0), float(head["analogs"]["frame_rate"] or 0)
    frames = int(head["points"]["last_frame"]) - int(head["points"]["first_frame"]) + 1
    if p_rate:
        info.rates_hz["markers"] = p_rate
        info.duration_s = frames / p_rate
    if a_rate and analog:
        info.rates_hz["analog"] = a_rate
    if p_units and points:
        info.units["position"] = str(p_units[0]).strip()
    for note in getattr(c, "springlike_repaired", []):
        info.notes.append(f"repaired in reading: {note}")
    return analog


def _kinarm(info: FileInfo, labels: list[str]) -> None:
    sides = [s for s in ("Right", "Left") if f"{s}_HandX" in labels]
    if sides:
        info.format += f", KINARM channels ({' and '.join(sides).lower()} arm)"
        if sides == ["Left"]:
            info.fit_options["arm"] = "left"
        if not any(f"{sides[0]}_FS_Force{a}" in labels for a in "XY"):
            info.notes.append(f"no {sides[0]}_FS_ForceX/Y: the exam has no force-sensor data, so no stiffness "
                              "can be fitted from it")


def _c3d(path: Path) -> FileInfo:
    from .c3d import open_c3d

    info = FileInfo(str(path), "C3D", "ezc3d")
    labels = _c3d_channels(info, open_c3d(path))
    _kinarm(info, labels)
    if "KINARM" not in info.format:
        markers = [c["name"] for c in info.channels if c["kind"] == "marker"]
        hand = f"{markers[0]}:x" if markers else "ANALOG_X"
        info.notes.append(f"not a KINARM file: name the channels, e.g. --columns x={hand},y={hand[:-1]}y,"
                          "fx=FORCE_X,fy=FORCE_Y (a marker's coordinate follows the last colon)")
    return info


def _zip(path: Path) -> FileInfo:
    import tempfile
    import zipfile

    from .c3d import open_c3d
    from .kinarm import exam_members

    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            trials, common = exam_members(names)
            info = FileInfo(str(path), f"Dexterit-E exam (zip of {len(trials)} C3D trial file(s))", "ezc3d")
            info.notes.append("trials in order: " + (", ".join(Path(n).name for n in trials[:12]) or "none")
                              + (" ..." if len(trials) > 12 else ""))
            others = [n for n in names if n not in trials and not n.endswith("/")]
            if others:
                info.notes.append("not trials (skipped): " + ", ".join(others[:8]) + (" ..." if len(others) > 8 else ""))
            if trials:
                with tempfile.TemporaryDirectory(prefix="springlike-info-") as tmp:
                    first = Path(tmp) / "first.c3d"
                    first.write_bytes(zf.read(trials[0]))
                    labels = _c3d_channels(info, open_c3d(first, f"{path}: {trials[0]}"))
                    _kinarm(info, labels)
                if info.duration_s is not None:
                    info.notes.append(f"durations are the first trial's ({Path(trials[0]).name})")
    except zipfile.BadZipFile as exc:
        raise RecordingError(f"{shown(path)}: not a readable zip file ({exc})") from None
    return info


def _nwb(path: Path) -> FileInfo:
    from .nwb import nwb_summary

    found = nwb_summary(path)
    info = FileInfo(str(path), "NWB (HDF5)", "pynwb", duration_s=found["duration_s"], channels=found["channels"])
    if found["rate_hz"]:
        info.rates_hz["samples"] = found["rate_hz"]
    info.units = {c["name"].rpartition("/")[2]: c["unit"] for c in found["channels"]
                  if c["name"] in ("acquisition/position", "acquisition/force")}
    info.notes.append(f"session start {found['session_start_time']}, {found['trials']} trial(s)"
                      + (", a springlike fit (processing/stiffness)" if found["fit"] else ""))
    if not found["springlike"]:
        info.notes.append("not written by springlike (no processing/springlike): springlike cannot fit it")
        info.fittable = False
    return info


def _mat(path: Path) -> FileInfo:
    import h5py

    from .matlab import _kinarm_root, load_mat
    from .matlab_objects import CLASS_KEY, is_nldat, nldat_channels

    v73 = h5py.is_hdf5(path)
    tree = load_mat(path)
    info = FileInfo(str(path), f"MATLAB {'v7.3 (HDF5)' if v73 else 'v5'}",
                    "h5py / mat-io" if v73 else "scipy.io / mat-io")
    mapping: dict[str, str] = {}
    for name, value in tree.items():
        entry: dict[str, Any] = {"name": name, "kind": "variable"}
        if isinstance(value, dict) and CLASS_KEY in value:
            entry["class"] = value[CLASS_KEY]
            entry["fields"] = [k for k in value if k != CLASS_KEY]
            if is_nldat(value):
                chans, data, t0, dt = nldat_channels(value, name, str(path))
                entry.update(class_="nldat", channels=chans, shape=list(data.shape), domainIncr_s=dt,
                             domainStart_s=t0)
                info.rates_hz.setdefault(name, 1.0 / dt)
                if info.duration_s is None:
                    info.duration_s = (data.shape[0] - 1) * dt
                if not mapping and data.shape[1] >= 2:
                    mapping = {"x": f"{name}:{chans[0]}", "fx": f"{name}:{chans[1]}"}
        elif isinstance(value, dict):
            entry["class"] = "struct"
            entry["fields"] = list(value)
        elif isinstance(value, list):
            entry["class"] = "cell or struct array"
            entry["shape"] = [len(value)]
        elif isinstance(value, str):
            entry["class"] = "char"
            entry["value"] = value[:40]
        else:
            arr = np.asarray(value)
            entry["class"] = str(arr.dtype)
            entry["shape"] = list(arr.shape)
        info.channels.append(entry)
    if _kinarm_root(tree) is not None:
        info.format += ", KINARM exam_load layout"
    elif mapping:
        info.fit_options["columns"] = ",".join(f"{k}={v}" for k, v in mapping.items())
        torque = any(str(v).split(":")[-1].lower().startswith("tq") for v in mapping.values())
        if torque:  # REKLAB's joint records: an angle and a torque channel
            info.fit_options["units"] = "position=rad,force=N*m"
        info.notes.append("an nldat's channels carry no units: give them with --units (position=rad,force=N*m for a "
                          "joint's angle and torque, proposed below when the channels are named tq...); REKLAB's "
                          "ankle torque, on the foot plate, has springlike's sign (measured: the inertia comes out "
                          "positive; with --force-sign -1 it is 42 SE below zero)")
    elif "t" not in tree:
        plain = [c["name"] for c in info.channels if c.get("class", "").startswith("float") and len(c.get("shape", [])) == 2]
        if plain:
            info.notes.append(f"no time vector: map the columns of {plain[0]!r} (e.g. --columns x={plain[0]}:0,"
                              f"fx={plain[0]}:1, counting from 0) and give the sampling rate with --rate HZ")
    return info


def _perturbation(info: FileInfo, path: Path, reader: dict[str, Any]) -> None:
    """The epochs the fit would use, read with the suggested options (or why the file cannot be fitted as is)."""
    import warnings

    from ..detect import with_epochs
    from .dispatch import read_recording
    from .csvfile import parse_columns

    options = dict(reader)
    if "columns" in info.fit_options and "columns" not in options:
        options["columns"] = parse_columns(info.fit_options["columns"])
    for key in ("force-topic", "pose-topic", "joint-topic", "phase-topic", "arm"):
        if key in info.fit_options:
            options.setdefault(key.replace("-", "_"), info.fit_options[key])
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rec = with_epochs(read_recording(path, **options))
    except SpringlikeError as exc:
        text = str(exc).removeprefix(str(path) + ": ")
        info.perturbation = {"kind": "unknown", "note": "not read as a recording as it is: "
                             + (text if len(text) <= 240 else text[:237] + "...")}
        return
    except (ValueError, IndexError, TypeError) as exc:  # a file an option does not fit: described, not fitted
        info.perturbation = {"kind": "unknown", "note": f"not read as a recording as it is: {type(exc).__name__}"}
        return
    info.notes += [str(w.message).removeprefix(str(path) + ": ") for w in caught
                   if issubclass(w.category, UserWarning)][:3]
    if info.duration_s is None:
        info.duration_s = float(rec.t[-1] - rec.t[0])
    info.rates_hz.setdefault("samples", rec.rate)
    info.units = info.units or dict(rec.metadata.get("units_in_file") or {})
    if rec.metadata.get("perturbation") == "continuous":
        info.perturbation = {"kind": "continuous", "note": "continuous perturbation (stochastic or multisine): "
                             "no ramp-and-hold epochs"}
        info.fit_options.setdefault("method", "frf")
        return
    epochs = rec.epochs
    dirs = sorted({round(e.direction_deg % 360.0) for e in epochs if e.direction_deg is not None})
    amps = sorted({round(1e3 * e.amplitude, 1) for e in epochs if e.amplitude is not None})
    kind = "ramp-hold" if len(epochs) > 1 else "one epoch"
    info.perturbation = {"kind": kind, "epochs": len(epochs), "epochs_from": rec.metadata.get("epochs_from"),
                         "directions_deg": dirs, "amplitudes_mm": amps}
    if len(epochs) == 1:
        info.fit_options.setdefault("method", "frf")

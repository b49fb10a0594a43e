"""MATLAB ``.mat`` files, any layout: v5 through scipy.io, v7.3 (HDF5) through h5py.

Columns are paths into the file, given with ``--columns``::

    t=time   x=data.hand:0   y=data.hand(:,2)   fx=rig.force(3).x   x=z_pf2:pos1

- ``name`` is a variable, ``.field`` a struct field (nested as deep as needed);
- ``(k)`` picks element k of a struct array, counting from 1 as MATLAB does;
- ``:j`` at the end picks column j of a matrix counting from 0, as numpy does
  (``z:0`` is the first column), and ``(:,j)`` the same column as MATLAB
  writes it, counting from 1 (``z(:,1)``). A vector needs no column; a
  matrix without one is an error.
- For an object, ``:name`` picks a channel by name: an ``nldat``'s
  ``chanNames`` (``z_pf2:tq1``) or a table's column (``trial:force``).

MATLAB objects (classdef objects, tables, strings) are read through mat-io
(`matlab_objects`). An ``nldat`` carries its own sampling (``domainStart``,
``domainIncr``): its channels need no time variable. A plain array without a
time vector takes ``rate`` (Hz) and ``start_time`` (s, default 0) instead
(``--rate``, ``--start-time``), which a file that has time refuses.

Without a mapping, the names are the variables ``t, x, y, fx, fy`` (and
``x_cmd, y_cmd, q1, q2`` when present). A file whose top-level struct has a
``c3d`` field is read as KINARM's ``exam_load`` output (see `kinarm`):
``data.c3d(i).Right_HandX``, ``ANALOG.RATE``, ``EVENTS.LABELS/TIMES``. Values
are SI unless ``--units`` says otherwise; the sidecar JSON with the file's
stem, when present, gives the metadata.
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
from ..errors import RecordingError
from ..jsonutil import read_sidecar, sidecar_path, to_jsonable
from ..recording import Recording
from . import units as _units
from .csvfile import OPTIONAL_COLUMNS, REQUIRED_COLUMNS, frame_to_recording, time_range
from .matlab_objects import CLASS_KEY, has_mcos, is_nldat, load_with_matio, nldat_channels

__all__ = ["read_mat", "write_mat", "load_mat", "resolve"]

_TOKEN = re.compile(r"^([A-Za-z_#][\w#]*)(?:\((\d+)\))?$")


def _h5_value(obj, f):
    import h5py

    cls = obj.attrs.get("MATLAB_class", b"")
    cls = cls.decode() if isinstance(cls, bytes) else str(cls)
    if isinstance(obj, h5py.Group):
        fields = [k for k in obj.keys() if not k.startswith("#")]
        refs = [isinstance(obj[k], h5py.Dataset) and obj[k].dtype == h5py.ref_dtype
                and (obj[k].attrs.get("MATLAB_class", b"") in (b"", "")) for k in fields]
        if fields and all(refs):  # a struct array: each field holds one reference per element
            n = obj[fields[0]].size
            return [{k: _h5_value(f[obj[k][()].ravel()[i]], f) for k in fields} for i in range(n)]
        return {k: _h5_value(obj[k], f) for k in fields}
    if obj.attrs.get("MATLAB_empty", 0):
        return np.zeros((0,))
    if obj.dtype == h5py.ref_dtype:  # a cell array
        return [_h5_value(f[r], f) for r in obj[()].T.ravel()]
    data = obj[()]
    if cls == "char":
        return "".join(chr(c) for c in np.asarray(data).T.ravel())
    return np.asarray(data).T  # MATLAB is column-major: h5py shows the dimensions reversed


def _h5_objects(f) -> bool:
    """Whether a v7.3 file holds MATLAB objects (tables, strings, classdef objects): h5py sees only their
    references into the #subsystem# group."""
    for k in f.keys():
        if k.startswith("#"):
            continue
        attrs = f[k].attrs
        if "MATLAB_object_decode" in attrs:
            return True
        cls = attrs.get("MATLAB_class", b"")
        if (cls.decode() if isinstance(cls, bytes) else str(cls)) not in ("", "double", "single", "char", "struct",
                                                                          "cell", "logical", "int8", "uint8",
                                                                          "int16", "uint16", "int32", "uint32",
                                                                          "int64", "uint64"):
            return True
    return False


def load_mat(path: Path) -> dict[str, Any]:
    """The file's variables as nested dicts, lists (struct and cell arrays) and arrays; MATLAB objects as
    dicts of their properties (``"__class__"``: their class), through mat-io."""
    import warnings

    import h5py
    import scipy.io
    from scipy.io.matlab import MatReadError

    if h5py.is_hdf5(path):  # v7.3 (MATLAB's 512-byte user block or none)
        try:
            with h5py.File(path, "r") as f:
                if _h5_objects(f):
                    objects = True
                else:
                    return {k: _h5_value(f[k], f) for k in f.keys() if not k.startswith("#")}
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise RecordingError(f"{path}: not a readable MATLAB v7.3 file ({exc})") from None
        if objects:
            return load_with_matio(path)
    try:
        with warnings.catch_warnings(record=True) as caught:  # scipy warns of the objects' "None" name
            warnings.simplefilter("always")
            loaded = scipy.io.loadmat(str(path), simplify_cells=True)
    except (MatReadError, ValueError, TypeError, OSError, EOFError, IndexError, KeyError, UnicodeDecodeError,
            NotImplementedError, MemoryError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RecordingError(f"{path}: not a readable MATLAB file ({text})") from None
    if has_mcos(loaded) or any("Duplicate variable name" in str(w.message) for w in caught):
        return load_with_matio(path)
    return {k: v for k, v in loaded.items() if not k.startswith("__")}


def _names(node: Any) -> str:
    if isinstance(node, dict):
        return ", ".join(node) or "none"
    return "none (not a struct)"


#: ``(:,j)``: MATLAB's column j, counted from 1, at the end of a path.
_MATLAB_COLUMN = re.compile(r"^(.*)\(\s*:\s*,\s*(\d+)\s*\)$")


def _split_column(spec: str) -> tuple[str, str | None]:
    """(path, column) of ``path:col`` (0-based or a name) or ``path(:,j)`` (1-based, given back 0-based)."""
    m = _MATLAB_COLUMN.match(spec.strip())
    if m:
        j = int(m.group(2))
        if j < 1:
            raise RecordingError(f"invalid column in {spec!r}: MATLAB's (:,j) counts from 1")
        return m.group(1), str(j - 1)
    path, sep, col = spec.partition(":")
    return path, (col if sep else None)


def resolve(tree: dict[str, Any], spec: str, source: str) -> np.ndarray:
    """The 1-D array at `spec` (``var.field(k).sub:j``; see the module docstring)."""
    path, col = _split_column(spec)
    node: Any = tree
    where = []
    for token in path.split("."):
        m = _TOKEN.match(token.strip())
        if not m:
            raise RecordingError(f"{source}: invalid path {spec!r}: expected var.field(k).sub:column")
        name, k = m.group(1), m.group(2)
        if not isinstance(node, dict) or name not in node or name == CLASS_KEY:
            what = "variable" if not where else f"field of {'.'.join(where)}"
            raise RecordingError(f"{source}: no {what} {name!r} (for {spec!r}); "
                                 f"{'the variables are' if not where else 'its fields are'}: {_names(node)}")
        node = node[name]
        where.append(token)
        if k is not None:
            items = node if isinstance(node, list) else list(np.atleast_1d(node)) if isinstance(node, np.ndarray) and node.dtype == object else [node]
            if not 1 <= int(k) <= len(items):
                raise RecordingError(f"{source}: {'.'.join(where)}: index {k} out of range 1..{len(items)}")
            node = items[int(k) - 1]
    if is_nldat(node):
        names, data, _, _ = nldat_channels(node, path, source)
        return _channel(data, names, col, path, spec, source)
    if isinstance(node, dict) and node.get(CLASS_KEY) == "table" and col is not None and col in node:
        node, col = node[col], None
    if isinstance(node, (dict, list, str)):
        raise RecordingError(f"{source}: {spec!r} is a {'struct' if isinstance(node, dict) else type(node).__name__}, "
                             "not a numeric array")
    arr = np.asarray(node)
    if arr.dtype.kind not in "fiub":
        raise RecordingError(f"{source}: {spec!r} is not numeric")
    arr = arr.astype(float)
    if col is not None:
        if not col.isdigit():
            raise RecordingError(f"{source}: invalid column in {spec!r}: expected :0, :1, ... (from 0) or (:,1), "
                                 "(:,2), ... (from 1)")
        j = int(col)
        if arr.ndim != 2 or not 0 <= j < arr.shape[1]:
            have = f"columns 0..{arr.shape[1] - 1}" if arr.ndim == 2 else "no columns"
            raise RecordingError(f"{source}: {path!r} has shape {arr.shape} ({have}); column {j} does not exist")
        return arr[:, j]
    if arr.ndim > 1 and sorted(arr.shape)[-2] > 1:
        raise RecordingError(f"{source}: {path!r} is a {arr.shape[0]}x{arr.shape[1]} matrix; name a column "
                             f"({path}:0, counting from 0)")
    return arr.ravel()


def _channel(data: np.ndarray, names: list[str], col: str | None, path: str, spec: str, source: str) -> np.ndarray:
    """One channel of an nldat's data, by name or by number (from 0)."""
    if col is None:
        if data.shape[1] == 1:
            return data[:, 0]
        raise RecordingError(f"{source}: {path!r} has {data.shape[1]} channels ({', '.join(names)}); name one "
                             f"({path}:{names[0]})")
    if col in names:
        return data[:, names.index(col)]
    if col.isdigit() and int(col) < data.shape[1]:
        return data[:, int(col)]
    raise RecordingError(f"{source}: {path!r} has no channel {col!r} (for {spec!r}); its channels are: "
                         f"{', '.join(names)}")


def _time_of(tree: dict[str, Any], mapping: dict[str, str], n: int, rate: float | None, start_time: float | None,
             source: str) -> tuple[np.ndarray | None, str | None]:
    """(t, where it came from) for a mapping without 't': an nldat's own sampling, or --rate; (None, None)
    when the mapping names 't'."""
    if "t" in mapping:
        if rate is not None or start_time is not None:
            raise RecordingError(f"{source}: --rate and --start-time are for arrays without a time vector; this "
                                 f"mapping takes time from {mapping['t']!r}")
        return None, None
    objects = {_split_column(spec)[0] for spec in mapping.values()}
    nldats = [o for o in objects if o in tree and is_nldat(tree[o])]
    if nldats:
        if rate is not None or start_time is not None:
            raise RecordingError(f"{source}: --rate and --start-time are for arrays without a time vector; nldat "
                                 f"{nldats[0]!r} carries its own (domainStart, domainIncr)")
        timing = {nldat_channels(tree[o], o, source)[2:] for o in nldats}
        if len(timing) > 1:
            raise RecordingError(f"{source}: the nldat objects {', '.join(sorted(nldats))} have different sampling")
        t0, dt = timing.pop()
        return t0 + dt * np.arange(n), f"nldat {sorted(nldats)[0]} (domainStart {t0:g} s, domainIncr {dt:g} s)"
    if rate is None:
        raise RecordingError(f"{source}: no time variable 't'; map one (--columns t=...) or give the sampling rate "
                             "of the arrays (--rate HZ)")
    t0 = 0.0 if start_time is None else float(start_time)
    return t0 + np.arange(n) / float(rate), f"--rate {float(rate):g} Hz from {t0:g} s"


def _kinarm_root(tree: dict[str, Any]) -> Any:
    for value in tree.values():
        if isinstance(value, dict) and "c3d" in value:
            return value["c3d"]
    return tree.get("c3d")


def _kinarm_trials(trials: Any, source: str, arm: str, mapping: dict[str, str] | None):
    from .kinarm import Trial, _arm, kinarm_columns

    items = trials if isinstance(trials, list) else list(trials) if isinstance(trials, np.ndarray) else [trials]
    out = []
    for i, tr in enumerate(items):
        if not isinstance(tr, dict):
            raise RecordingError(f"{source}: c3d({i + 1}) is not a struct")
        name = str(tr.get("FILE_NAME") or f"trial {i + 1}")
        where = f"{source}: c3d({i + 1})"
        m = mapping or kinarm_columns([k for k, v in tr.items() if not isinstance(v, (dict, list, str))], arm, where)
        try:
            rate = float(np.asarray(tr["ANALOG"]["RATE"]).ravel()[0])
        except (KeyError, TypeError, IndexError):
            raise RecordingError(f"{where}: no ANALOG.RATE (the sampling rate)") from None
        data = {ours: resolve(tr, name_, where) for ours, name_ in m.items()}
        n = len(data["fx"])
        frame = pd.DataFrame({"t": np.arange(n) / rate, **data})
        ev = tr.get("EVENTS") or {}
        labels, times = ev.get("LABELS", []), np.atleast_1d(np.asarray(ev.get("TIMES", []), float)).ravel()
        labels = [labels] if isinstance(labels, str) else list(labels)
        events = [(str(lab).strip(), float(t)) for lab, t in zip(labels, times)]
        group = tr.get(f"{_arm(arm).upper()}_KINARM") or {}
        links = None
        if isinstance(group, dict) and "L1_L" in group and "L2_L" in group:
            links = [float(np.asarray(group["L1_L"]).ravel()[0]), float(np.asarray(group["L2_L"]).ravel()[0])]
        out.append(Trial(name, frame, {}, events, links))
    return out


def read_mat(path: str | os.PathLike, *, columns: dict[str, str] | None = None, arm: str = "right",
             force_sign: float | None = None, units: dict[str, str] | None = None, start: float | None = None,
             end: float | None = None, onset_event: str | None = None, rate: float | None = None,
             start_time: float | None = None) -> Recording:
    """Read a ``.mat`` file (see the module docstring for the path syntax, objects, `rate` and the KINARM
    layout)."""
    from .kinarm import read_kinarm_trials

    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    tree = load_mat(path)
    kin = _kinarm_root(tree)
    if kin is not None:
        if rate is not None or start_time is not None:
            raise RecordingError(f"{path}: --rate and --start-time are for arrays without a time vector; an "
                                 "exam_load file has ANALOG.RATE")
        trials = _kinarm_trials(kin, str(path), arm, columns)
        return read_kinarm_trials(trials, str(path), force_sign=force_sign, units=units, start=start, end=end,
                                  onset_event=onset_event, meta=read_sidecar(path))
    if onset_event is not None:
        raise RecordingError(f"{path}: --onset-event needs KINARM's EVENTS, and this .mat is not an exam_load file")
    if columns:  # the user's mapping, and the time variable t when the file has one
        mapping = {"t": "t", **columns}
    else:  # the variables named as the columns are
        mapping = {c: c for c in REQUIRED_COLUMNS}
        mapping.update({c: c for c in (*OPTIONAL_COLUMNS, "q1", "q2") if c in tree and c not in ("epoch", "phase")})
    if mapping.get("t") == "t" and "t" not in tree:  # no time variable: an nldat's sampling, or --rate
        mapping.pop("t")
    data = {ours: resolve(tree, spec, str(path)) for ours, spec in mapping.items()}
    lengths = {k: v.size for k, v in data.items()}
    if len(set(lengths.values())) != 1:
        raise RecordingError(f"{path}: the columns have different lengths: "
                             + ", ".join(f"{k} {n}" for k, n in lengths.items()))
    meta = read_sidecar(path)
    t, origin = _time_of(tree, mapping, next(iter(lengths.values())), rate, start_time, str(path))
    if t is not None:
        data = {"t": t, **data}
        meta["time_from"] = origin
    frame = time_range(pd.DataFrame(data, copy=False), start, end)
    return frame_to_recording(frame, meta, str(path), force_sign=force_sign,
                              units=units, ranged=start is not None)


def write_mat(recording: Recording, path: str | os.PathLike, *, force: bool = False, arm: str = "Right") -> Path:
    """Write `recording` as a MATLAB v5 file in ``exam_load``'s layout (``data.c3d`` with one trial of
    KINARM-named channels, ``ANALOG.RATE``, SI units) plus a sidecar JSON with the metadata."""
    import scipy.io

    path = Path(path)
    side = sidecar_path(path)
    check_writable(side, force=force)
    if recording.dof != 2:
        raise RecordingError(f"{path}: exam_load's (KINARM's) layout is planar (x, y), and this recording has "
                             f"{recording.dof} degree(s) of freedom; write it as .csv, .parquet or .mcap")
    dt = np.diff(recording.t)
    if np.ptp(dt) > 1e-6 * dt.mean():
        raise RecordingError(f"{path}: exam_load's layout needs a uniform sampling rate; this recording's steps vary "
                             f"from {dt.min():.6g} to {dt.max():.6g} s")
    col = lambda v: np.asarray(v, float).reshape(-1, 1)  # noqa: E731
    trial: dict[str, Any] = {f"{arm}_HandX": col(recording.position[:, 0]), f"{arm}_HandY": col(recording.position[:, 1]),
                             f"{arm}_FS_ForceX": col(recording.force[:, 0]), f"{arm}_FS_ForceY": col(recording.force[:, 1])}
    if recording.commanded is not None:
        trial[f"{arm}_HandX_cmd"], trial[f"{arm}_HandY_cmd"] = col(recording.commanded[:, 0]), col(recording.commanded[:, 1])
    if recording.joint_angles is not None:
        for j in range(recording.joint_angles.shape[1]):
            trial[f"{arm}_L{j + 1}Ang"] = col(recording.joint_angles[:, j])
    trial["ANALOG"] = {"RATE": float(1.0 / dt.mean())}
    trial["FILE_NAME"] = path.stem
    links = recording.metadata.get("link_lengths_m")
    if links is not None and len(links) >= 2:
        trial[f"{arm.upper()}_KINARM"] = {"L1_L": float(links[0]), "L2_L": float(links[1])}
    meta = {k: v for k, v in recording.metadata.items() if k != "source"}
    meta.update(force_sign=1.0, units=_units.si_units())
    with atomic_path(path, force=force) as tmp, atomic_path(side, force=force) as tmp_side:
        with open(tmp, "wb") as f:
            scipy.io.savemat(f, {"data": {"c3d": trial}}, do_compression=True)
        tmp_side.write_text(json.dumps(to_jsonable(meta), indent=2), encoding="utf-8")
    return path

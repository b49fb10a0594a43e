"""Message streams to a Recording: what every log of timestamped messages (MCAP, rosbag2, ROS 1) shares.

A reader decodes its file into `Streams`: the force and handle-position
messages with their stamps (ns), optional joint angles and phase markers, and
the transforms needed for ``pose_frame``. `assemble` then does the rest the
same way for every format: sorts and de-duplicates stamps, takes the handle
position from TF when asked, rotates the wrench into the pose frame, checks
which axes moved (the degrees of freedom: x; x, y; or x, y, z, or ``dof``),
interpolates position and joints onto the force's instants, applies the time
range, units and force sign, and labels phases.

Topic selection is shared too (`select_topic`): a topic is found by message
type when exactly one topic has it, else it is named with ``--force-topic``,
``--pose-topic``, ``--joint-topic`` or ``--phase-topic``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..epochs import PHASES, drop_leading_partial, drop_trailing_partial
from ..errors import DataWarning, RecordingError, plain
from ..recording import Recording
from . import units as _units

__all__ = ["GrowingArray", "Streams", "assemble", "select_topic", "topics_text", "clean_times", "merge_streams", "DOFS"]


class GrowingArray:
    """An array of shape (n,) or (n, width) appended to in place.

    Its capacity grows by half through ``ndarray.resize`` (a realloc, which for
    large blocks remaps pages instead of copying), so a read never holds two
    copies of a stream, as joining per-chunk pieces with ``np.concatenate`` did.
    `take` trims the buffer and hands it over.
    """

    def __init__(self, dtype, width: int = 0, capacity: int = 0) -> None:
        self.dtype, self.width, self.n = np.dtype(dtype), width, 0
        self._a: np.ndarray | None = None
        self._capacity = max(int(capacity), 0)

    def _shape(self, rows: int, width: int) -> tuple[int, ...]:
        return (rows,) if width == 0 else (rows, width)

    def append(self, values: np.ndarray) -> None:
        k = values.shape[0]
        if self._a is None:
            if self.width == 0 and values.ndim == 2:  # the width comes with the first values
                self.width = values.shape[1]
            self._a = np.empty(self._shape(max(self._capacity, k, 16), self.width), self.dtype)
        if self.n + k > self._a.shape[0]:
            self._a.resize(self._shape(max(self.n + k, self._a.shape[0] * 3 // 2), self.width), refcheck=False)
        self._a[self.n : self.n + k] = values
        self.n += k

    def take(self) -> np.ndarray:
        if self._a is None:
            return np.zeros(self._shape(0, self.width), self.dtype)
        a, self._a = self._a, None
        if a.shape[0] != self.n:
            a.resize(self._shape(self.n, self.width), refcheck=False)
        return a


@dataclass
class Streams:
    """Decoded messages of one log (or of several files of one split log)."""

    source: str
    force_t: np.ndarray  # int64 ns
    force: np.ndarray  # (n, 3) N, in force_frame
    pose_t: np.ndarray | None = None  # None when the position comes from TF
    pose: np.ndarray | list | None = None  # (m, 3) m, or its columns [x, y, z]
    joints: tuple[np.ndarray, np.ndarray] | None = None  # (stamps ns, (k, n_joints) rad)
    markers: list[tuple[int, str]] = field(default_factory=list)  # (ns, phase)
    force_frame: str = ""
    transforms: Any = None  # a tf.TransformBuffer when the file has /tf
    meta: dict[str, Any] = field(default_factory=dict)
    t0: int | None = None  # ns that is t = 0
    time_source: str = "header"
    declared_units: dict[str, str] | None = None  # None: SI, as ROS messages are (REP 103)


def topics_text(table: dict[int, tuple[str, str]]) -> str:
    """``/force (geometry_msgs/msg/WrenchStamped), ...`` for an error message."""
    return ", ".join(f"{t} ({n})" for t, n in sorted(set(table.values()))) or "none"


def select_topic(table: dict[int, tuple[str, str]], source: str, role: str, types: tuple[str, ...],
                 topic: str | None, required: bool) -> list[int]:
    """Ids (channels, connections) of the topic of `role`: the named one, else the one topic of its types.

    `table` maps each id to (topic, message type).
    """
    if topic is not None:
        ids = [i for i, (t, _) in table.items() if t == topic]
        if not ids:
            raise RecordingError(f"{source}: no topic {topic!r}; topics are: {topics_text(table)}")
        bad = [table[i][1] for i in ids if table[i][1] not in types]
        if bad:
            raise RecordingError(f"{source}: topic {topic!r} has type {bad[0]}, expected {' or '.join(types)}")
        return ids
    topics = sorted({t for t, n in table.values() if n in types})
    if len(topics) == 1:
        return [i for i, (t, _) in table.items() if t == topics[0]]
    if not topics:
        if required:
            raise RecordingError(f"{source}: no {' or '.join(types)} topic for the {role}; topics are: {topics_text(table)}")
        return []
    if required:
        raise RecordingError(f"{source}: several {role} topics ({', '.join(topics)}); name one with --{role}-topic")
    return []


def clean_times(name: str, t: np.ndarray, *rest: np.ndarray, source: str):
    """Sort by time; drop exact duplicates with a warning (an error when more than 1 % are duplicated).

    Already increasing times (the usual case) are returned as they are, without copies.
    """
    if t.size < 2 or bool(np.all(t[1:] > t[:-1])):
        return (t, *rest)
    order = np.argsort(t, kind="stable")
    backward = int(np.sum(np.diff(t) < 0))
    t = t[order]
    rest = tuple(r[order] for r in rest)
    dup = np.concatenate([[False], np.diff(t) == 0])
    if dup.any() or backward:
        n_dup = int(dup.sum())
        if n_dup > 0.01 * t.size:
            raise RecordingError(f"{source}: {n_dup} of {t.size} {name} timestamps are duplicated; the time base is broken")
        warnings.warn(f"{source}: {name} stream: dropped {n_dup} duplicated and re-ordered {backward} "
                      "out-of-order timestamps", DataWarning, stacklevel=4)
        t = t[~dup]
        rest = tuple(r[~dup] for r in rest)
    return (t, *rest)


def _pose_columns(pose: np.ndarray | list) -> list[np.ndarray]:
    """The columns [x, y(, z)] of a pose stream held as an (m, k) array or as columns."""
    return [pose[:, k] for k in range(pose.shape[1])] if isinstance(pose, np.ndarray) else list(pose)


def merge_streams(parts: list[Streams], source: str) -> Streams:
    """One Streams from the files of a split log, in order; t = 0 and metadata come from the first."""
    first = parts[0]
    cat = lambda xs, width: np.concatenate(xs) if xs else np.zeros((0, width))  # noqa: E731
    out = Streams(source=source, force_t=np.concatenate([p.force_t for p in parts]).astype(np.int64),
                  force=cat([p.force for p in parts], 3), force_frame=first.force_frame, meta=first.meta,
                  t0=first.t0, time_source=first.time_source, declared_units=first.declared_units,
                  markers=[m for p in parts for m in p.markers], transforms=first.transforms)
    if all(p.pose_t is not None for p in parts):
        out.pose_t = np.concatenate([p.pose_t for p in parts]).astype(np.int64)
        cols = [_pose_columns(p.pose) for p in parts]
        out.pose = [np.concatenate([c[k] for c in cols]) for k in range(min(len(c) for c in cols))]
    joints = [p.joints for p in parts if p.joints is not None]
    if joints:
        widths = {j[1].shape[1] for j in joints}
        if len(widths) != 1:
            raise RecordingError(f"{source}: the files carry different numbers of joints {sorted(widths)}")
        out.joints = (np.concatenate([j[0] for j in joints]), np.concatenate([j[1] for j in joints]))
    for p in parts[1:]:
        if p.transforms is not None and out.transforms is not None:
            out.transforms.extend(p.transforms)
    return out


def _since(stamps: np.ndarray, t0: int) -> np.ndarray:
    """ns from t0 as float: the integer difference is exact, then cast (in place when the array is ours)."""
    if stamps.flags.writeable and stamps.flags.owndata:
        stamps -= t0
        return stamps.astype(float)
    return (stamps - t0).astype(float)


def _phase_labels(t_ns: np.ndarray, markers: list[tuple[int, str]], source: str) -> np.ndarray:
    markers = sorted(markers)
    labels = [m[1] for m in markers]
    bad = [x for x in labels if x not in PHASES]
    if bad:
        raise RecordingError(f"{source}: phase marker {plain(bad[0])} is not one of {', '.join(PHASES)}")
    times = np.array([m[0] for m in markers], dtype=t_ns.dtype)
    idx = np.searchsorted(times, t_ns, side="right") - 1
    return np.array(labels + ["baseline"])[idx]  # idx -1 (before the first marker) is the last: baseline


#: The degrees of freedom a message log may be read as (``--dof``).
DOFS = (1, 2, 3)


def _moved_dof(ranges: list[float], planar_tol: float, dof: int | None, source: str) -> int:
    """The degrees of freedom of a pose stream whose axes span `ranges` (m): 3 when z moved by more than
    `planar_tol`, else the plane (2); or `dof`, which must not drop an axis that moved. (A pose whose y stays
    still is read in the plane, where the fit says that it moved along one line: a 1-D recording is asked
    for with dof 1, or named by the file's springlike metadata.)"""
    moved = [r > planar_tol for r in ranges]
    found = 3 if len(moved) > 2 and moved[2] else 2
    if dof is None:
        return found
    found = 3 if found == 3 else 2 if len(moved) > 1 and moved[1] else 1
    if dof not in DOFS:
        raise RecordingError(f"invalid value for the 'dof' parameter: expected 1, 2 or 3, but got {dof!r}")
    if found > dof:
        axis = "xyz"[found - 1]
        raise RecordingError(f"{source}: the handle moves in {axis} by {1e3 * ranges[found - 1]:.3g} mm (more than "
                             f"{1e3 * planar_tol:g} mm), so it is not a {dof}-D recording; read it as "
                             f"{found}-D (--dof {found}, or no --dof)")
    return dof


def assemble(s: Streams, *, start: float | None = None, end: float | None = None, force_sign: float | None = None,
             planar_tol: float = 1e-3, units: dict[str, str] | None = None, pose_frame: str | None = None,
             ranged_read: bool = False, dof: int | None = None) -> Recording:
    """The Recording of decoded streams (see the module docstring); `ranged_read`: only part of the file was
    read. `dof`: the degrees of freedom to read (default: the metadata's, else what moved)."""
    source = s.source
    in_range = " in the time range" if ranged_read else ""
    if s.force_t.size == 0:
        raise RecordingError(f"{source}: the force topic has no messages{in_range}")
    declared = s.declared_units if s.declared_units is not None else {"time": "s", "position": "m", "force": "N",
                                                                      "angle": "rad"}  # REP 103
    resolved = _units.resolve_units(units, declared, source)
    k_time, k_pos = _units.scale(resolved, "time"), _units.scale(resolved, "position")
    k_force, k_angle = _units.scale(resolved, "force"), _units.scale(resolved, "angle")
    # The streams are consumed: each array is dropped from `s` once used, so that a long file's
    # reading peaks below twice the finished Recording (see tests/benchmarks/bench_mcap_memory.py).
    stamps_f, force = clean_times("force", s.force_t, s.force, source=source)
    s.force_t = s.force = None
    t0 = s.t0
    if pose_frame is not None:
        if s.transforms is None:
            raise RecordingError(f"{source}: --pose-frame needs /tf or /tf_static messages, and the file has none")
        parent, child = pose_frame
        stamps_p = stamps_f
        pos = s.transforms.origin(parent, child, stamps_f)
        cols = [pos[:, k] for k in range(pos.shape[1])]
        del pos
        if s.force_frame and s.force_frame != parent:
            rot = s.transforms.rotation(parent, s.force_frame, stamps_f)
            force = np.einsum("nij,nj->ni", rot, force)
    else:
        if s.pose_t is None or s.pose_t.size == 0:
            raise RecordingError(f"{source}: the position topic has no messages{in_range}")
        cols = _pose_columns(s.pose)
        stamps_p, *cols = clean_times("position", s.pose_t, *cols, source=source)
        s.pose_t = s.pose = None
    if t0 is None:
        t0 = int(min(stamps_f.min(), stamps_p.min()))
    ranges = [k_pos * float(np.ptp(c)) if c.size else 0.0 for c in cols]
    declared_dof = s.meta.get("dof") if dof is None and s.meta.get("dof") in DOFS else None
    d = _moved_dof(ranges, planar_tol, dof if dof is not None else declared_dof, source)
    keep = (stamps_f >= stamps_p[0]) & (stamps_f <= stamps_p[-1])
    if start is not None:
        keep &= stamps_f >= t0 + int(round(start * 1e9))
    if end is not None:
        keep &= stamps_f <= t0 + int(round(end * 1e9))
    n_keep = int(np.count_nonzero(keep))
    if n_keep < 2:
        raise RecordingError(f"{source}: fewer than 2 force samples overlap the position stream" +
                             (" in the time range" if start is not None or end is not None else ""))
    if n_keep < keep.size:
        stamps_f, force = stamps_f[keep], force[keep]
    del keep
    same = stamps_p is stamps_f
    rel_f = _since(stamps_f, t0)
    del stamps_f
    rel_p = rel_f if same else _since(stamps_p, t0)
    del stamps_p
    position = np.empty((rel_f.size, d))
    for k in range(d):  # one column at a time, each dropped once interpolated
        position[:, k] = np.interp(rel_f, rel_p, cols[k])
        cols[k] = None
    del cols, rel_p
    if k_pos != 1.0:
        position *= k_pos
    _units.warn_if_mm(position, resolved, source)
    joint_angles = None
    if s.joints is not None and s.joints[1].size:
        jt, q = clean_times("joint", s.joints[0], s.joints[1], source=source)
        rel_j = (jt - t0).astype(float)
        joint_angles = k_angle * np.column_stack([np.interp(rel_f, rel_j, q[:, k]) for k in range(q.shape[1])])
    phase = _phase_labels(rel_f, [(float(m - t0), p) for m, p in s.markers], source) if s.markers else None
    if k_time != 1.0:
        rel_f *= k_time
    rel_f /= 1e9  # now t, s (the same rounding as k_time * ns / 1e9)
    if phase is not None and start is not None:
        phase, _ = drop_leading_partial(phase)
    if phase is not None:
        phase, _ = drop_trailing_partial(phase, source=source, t=rel_f)
    meta = dict(s.meta)
    sign = force_sign if force_sign is not None else meta.get("force_sign", 1.0)
    if sign not in (1, -1, 1.0, -1.0):
        raise RecordingError(f"{source}: invalid force_sign {plain(sign)}; expected 1 or -1")
    coordinates = _units.coordinates_of(resolved, source)
    meta.update(source=source, force_sign=1.0 if force_sign is None else float(sign), start_time_ns=int(t0),
                time_source=s.time_source, units=_units.si_units(coordinates), units_in_file=_units.in_file(resolved),
                coordinates=coordinates)
    if pose_frame is not None:
        meta["pose_frame"] = f"{pose_frame[0]}:{pose_frame[1]}"
        meta["force_frame"] = s.force_frame or pose_frame[0]
    meta["dof"] = d
    k = float(sign) * k_force
    if k != 1.0 or force.shape[1] != d:
        force = k * force[:, :d]
    for a in (rel_f, position, force, phase):
        if a is not None and a.flags.owndata:
            a.setflags(write=False)  # handed to the Recording without a copy
    try:
        return Recording(t=rel_f, position=position, force=force, joint_angles=joint_angles, phase=phase, metadata=meta)
    except RecordingError as exc:
        raise RecordingError(f"{source}: {exc}") from None

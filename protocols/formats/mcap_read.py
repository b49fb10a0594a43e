"""Read MCAP recordings: the ROS 2 profile and JSON channels.

ROS 2: force from ``geometry_msgs/msg/WrenchStamped``, handle position from
``geometry_msgs/msg/PoseStamped`` or ``PointStamped``, optional
``sensor_msgs/msg/JointState`` (joint angles, rad) and optional
``std_msgs/msg/String`` phase markers (each message names the phase that
starts at its log time). Topics are found by type when one topic has it, else
named with `force_topic` / `pose_topic` / `joint_topic` / `phase_topic`.
Header stamps are the time base unless ``time_source="log"``. Position and
joint angles are linearly interpolated onto the force stream's instants.

JSON channels (message encoding ``json``): a force channel has fields ``fx,
fy`` (N), a position channel ``x, y`` (m) (``z`` optional), optional joint
channel ``q`` (list, rad) and phase channel ``phase`` (str); each message may
carry ``t`` (s from the start) — else, or with ``time_source="log"``, its
log time is used. Field names are
mapped with `columns` as for CSV (``{"fx": "force_x"}``); channels are told
apart by the fields their jsonschema (or first message) declares.

Times are seconds from the file's start: the ``start_time_ns`` that springlike
writes into its metadata, else the first message's log time. `start` and `end`
(s) select a range; on an indexed file only the chunks overlapping it are read.
"""

from __future__ import annotations

import json
import os
import struct
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError

from ..errors import DataWarning, RecordingError, TruncatedFileWarning, plain
from ..epochs import PHASES, drop_leading_partial, drop_trailing_partial
from ..metadata import validate_metadata
from .mcap_scan import McapIndex, iter_chunks, message_fields, open_index
from ..recording import Recording
from .ros2_cdr import FORCE_TYPE, JOINT_TYPE, POSE_TYPES, STRING_TYPE, decode_joint_state_fixed, decode_stamped

__all__ = ["read_mcap", "TIME_SOURCES", "METADATA_NAME"]

TIME_SOURCES = ("header", "log")
METADATA_NAME = "springlike"
_ROLES = {"force": (FORCE_TYPE,), "pose": POSE_TYPES, "joint": (JOINT_TYPE,), "phase": (STRING_TYPE,)}
_RANGE_MARGIN_NS = 1_000_000_000  # header stamps may lead or lag log time; 1 s is ample


def _topics_text(idx: McapIndex) -> str:
    items = sorted((c.topic, idx.schemas[c.schema_id].name if c.schema_id in idx.schemas else c.message_encoding)
                   for c in idx.channels.values())
    return ", ".join(f"{t} ({n})" for t, n in items) or "none"


def _select(idx: McapIndex, role: str, types: tuple[str, ...], topic: str | None, required: bool) -> list[int]:
    """Channel ids carrying the topic of `role`: the named one, else the one topic of its types."""
    def type_of(c):
        s = idx.schemas.get(c.schema_id)
        return s.name if s is not None else ""

    if topic is not None:
        ids = [c.id for c in idx.channels.values() if c.topic == topic]
        if not ids:
            raise RecordingError(f"{idx.path}: no topic {topic!r}; topics are: {_topics_text(idx)}")
        bad = [type_of(idx.channels[i]) for i in ids if type_of(idx.channels[i]) not in types]
        if bad:
            raise RecordingError(f"{idx.path}: topic {topic!r} has type {bad[0]}, expected {' or '.join(types)}")
        return ids
    topics = sorted({c.topic for c in idx.channels.values() if type_of(c) in types})
    if len(topics) == 1:
        return [c.id for c in idx.channels.values() if c.topic == topics[0]]
    if not topics:
        if required:
            raise RecordingError(f"{idx.path}: no {' or '.join(types)} topic for the {role}; topics are: {_topics_text(idx)}")
        return []
    if required:
        raise RecordingError(f"{idx.path}: several {role} topics ({', '.join(topics)}); name one with --{role}-topic")
    return []


def _all_roles(idx: McapIndex, force_topic, pose_topic, joint_topic, phase_topic) -> dict[str, list[int]]:
    """Channel ids of the force and pose topics (required) and of the joint and phase topics (optional)."""
    named = {"force": force_topic, "pose": pose_topic, "joint": joint_topic, "phase": phase_topic}
    return {role: _select(idx, role, _ROLES[role], named[role], role in ("force", "pose")) for role in _ROLES}


class _Streams:
    """Per-channel decoded arrays, accumulated chunk by chunk."""

    def __init__(self) -> None:
        self.parts: dict[int, list[tuple]] = {}

    def add(self, cid: int, *arrays) -> None:
        self.parts.setdefault(cid, []).append(arrays)

    def get(self, ids: list[int], width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        parts = [p for cid in ids for p in self.parts.get(cid, [])]
        if not parts:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, width))
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]))


def _generic_decoder(schema):
    from mcap_ros2.decoder import DecoderFactory

    return DecoderFactory().decoder_for("cdr", schema)


def _decode_ros2(idx: McapIndex, want: dict[int, str], log_range) -> tuple[_Streams, dict[int, list]]:
    streams, strings = _Streams(), {}
    decoders: dict[int, Any] = {}
    for chunk in iter_chunks(idx, log_range):
        for cid, offs in chunk.offsets.items():
            if not idx.indexed:
                want.update(_ros2_roles(idx, [cid]))
            role = want.get(cid)
            if role is None or offs.size == 0:
                continue
            log_t, data, size = message_fields(chunk.buf, offs)
            schema = idx.schemas[idx.channels[cid].schema_id]
            if role in ("force", "pose"):
                stamps, values, ok = decode_stamped(chunk.buf, data, size, 3)
                if not ok.all():
                    dec = decoders.setdefault(cid, _generic_decoder(schema))
                    for i in np.flatnonzero(~ok):
                        msg = dec(chunk.buf[data[i] : data[i] + size[i]].tobytes())
                        stamps[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                        vec = msg.wrench.force if role == "force" else (
                            msg.pose.position if hasattr(msg, "pose") else msg.point)
                        values[i] = (vec.x, vec.y, vec.z)
                streams.add(cid, stamps, log_t, values)
            elif role == "joint":
                fixed = decode_joint_state_fixed(chunk.buf, data, size)
                if fixed is None:
                    dec = decoders.setdefault(cid, _generic_decoder(schema))
                    msgs = [dec(chunk.buf[d : d + s].tobytes()) for d, s in zip(data, size)]
                    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs], np.int64)
                    k = {len(m.position) for m in msgs}
                    if len(k) != 1:
                        raise RecordingError(f"{idx.path}: JointState messages carry different numbers of joints {sorted(k)}")
                    fixed = (stamps, np.array([list(m.position) for m in msgs], dtype=float))
                streams.add(cid, fixed[0], log_t, fixed[1])
            else:  # phase markers: few messages
                for d, s, lt in zip(data, size, log_t):
                    raw = chunk.buf[d : d + s].tobytes()
                    n = int(np.frombuffer(raw, "<u4", 1, 4)[0]) if len(raw) >= 8 else 0
                    strings.setdefault(cid, []).append((int(lt), raw[8 : 8 + max(n - 1, 0)].decode(errors="replace")))
    return streams, strings


def _ros2_roles(idx: McapIndex, ids) -> dict[int, str]:
    out = {}
    for cid in ids:
        c = idx.channels.get(cid)
        s = idx.schemas.get(c.schema_id) if c is not None else None
        if s is None or c.message_encoding != "cdr":
            continue
        for role, types in _ROLES.items():
            if s.name in types:
                out[cid] = role
    return out


def _json_fields(idx: McapIndex, cid: int) -> set[str]:
    s = idx.schemas.get(idx.channels[cid].schema_id)
    if s is None or not s.data:
        return set()
    try:
        obj = json.loads(s.data)
        return set(obj.get("properties", {})) if isinstance(obj, dict) else set()
    except (json.JSONDecodeError, UnicodeDecodeError):
        return set()


def _decode_json(idx: McapIndex, log_range, names: dict[str, str]) -> dict[int, list[tuple[int, dict]]]:
    msgs: dict[int, list[tuple[int, dict]]] = {}
    for chunk in iter_chunks(idx, log_range):
        for cid, offs in chunk.offsets.items():
            c = idx.channels.get(cid)
            if c is None or c.message_encoding != "json" or offs.size == 0:
                continue
            log_t, data, size = message_fields(chunk.buf, offs)
            out = msgs.setdefault(cid, [])
            for d, s, lt in zip(data, size, log_t):
                try:
                    obj = json.loads(chunk.buf[d : d + s].tobytes())
                except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                    raise RecordingError(f"{idx.path}: topic {c.topic!r}: a message is not valid JSON ({exc})") from None
                if isinstance(obj, dict):
                    out.append((int(lt), obj))
    return msgs


def _clean_times(name: str, t: np.ndarray, *rest: np.ndarray, source: str):
    """Sort by time; drop exact duplicates with a warning (an error when more than 1 % are duplicated)."""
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


def _read_metadata(idx: McapIndex) -> dict[str, Any]:
    for m in idx.metadata:
        if m.name == METADATA_NAME and "json" in m.metadata:
            try:
                meta = json.loads(m.metadata["json"])
            except json.JSONDecodeError:
                raise RecordingError(f"{idx.path}: springlike metadata record is not valid JSON") from None
            except RecursionError:
                raise RecordingError(f"{idx.path}: springlike metadata record is nested too deeply to read") from None
            if isinstance(meta, dict):
                return validate_metadata(meta, f"{idx.path} (springlike metadata record)")
    return {}


def _phase_labels(t_ns: np.ndarray, markers: list[tuple[int, str]], source: str) -> np.ndarray:
    markers = sorted(markers)
    labels = [m[1] for m in markers]
    bad = [x for x in labels if x not in PHASES]
    if bad:
        raise RecordingError(f"{source}: phase marker {plain(bad[0])} is not one of {', '.join(PHASES)}")
    times = np.array([m[0] for m in markers], dtype=np.int64)
    idx = np.searchsorted(times, t_ns, side="right") - 1
    return np.where(idx >= 0, np.array(labels + ["baseline"])[idx], "baseline")


def read_mcap(path: str | os.PathLike, *, force_topic: str | None = None, pose_topic: str | None = None,
              joint_topic: str | None = None, phase_topic: str | None = None, time_source: str = "header",
              start: float | None = None, end: float | None = None, force_sign: float | None = None,
              columns: dict[str, str] | None = None, planar_tol: float = 1e-3,
              validate_crcs: bool = True) -> Recording:
    """Read an MCAP recording (ROS 2 profile or JSON channels) into a Recording.

    Parameters
    ----------
    path : path-like
        The .mcap file (or a rosbag2 folder holding exactly one).
    force_topic, pose_topic, joint_topic, phase_topic : str, optional
        Topic names, needed only when a type occurs on several topics.
    time_source : {'header', 'log'}
        Header stamps (JSON: the ``t`` field) as the time base (default), or MCAP log times.
    start, end : float, optional
        Time range, s from the file's start.
    force_sign : {1, -1}, optional
        -1 for a sensor reporting the force on the hand (default: metadata, else 1).
    columns : dict, optional
        Field-name mapping for JSON channels.
    planar_tol : float
        Largest allowed range of the handle's z, m (default 1e-3).
    validate_crcs : bool
        Check each chunk's CRC-32 (default True; a flipped byte otherwise decodes into absurd numbers).

    Raises
    ------
    RecordingError
        For a missing, non-MCAP or corrupt file, missing or ambiguous topics, bad samples.

    Warns
    -----
    TruncatedFileWarning
        The file ends early; the messages before the cut are returned.
    DataWarning
        Duplicated stamps were dropped.
    """
    try:
        return _read_mcap(path, force_topic=force_topic, pose_topic=pose_topic, joint_topic=joint_topic,
                          phase_topic=phase_topic, time_source=time_source, start=start, end=end,
                          force_sign=force_sign, columns=columns, planar_tol=planar_tol,
                          validate_crcs=validate_crcs)
    except RecordingError:
        raise
    except (McapError, struct.error, IndexError, KeyError, ValueError, UnicodeDecodeError, OverflowError,
            EOFError, AttributeError) as exc:  # a damaged file can break any layer of the decoding
        raise RecordingError(f"{path}: corrupt MCAP file ({type(exc).__name__}: {exc})") from None


def _read_mcap(path: str | os.PathLike, *, force_topic: str | None = None, pose_topic: str | None = None,
              joint_topic: str | None = None, phase_topic: str | None = None, time_source: str = "header",
              start: float | None = None, end: float | None = None, force_sign: float | None = None,
              columns: dict[str, str] | None = None, planar_tol: float = 1e-3,
              validate_crcs: bool = True) -> Recording:
    """The reader behind `read_mcap` (same parameters)."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if len(files) != 1:
            raise RecordingError(f"{path}: a rosbag2 folder must hold exactly one .mcap file, found {len(files)}")
        path = files[0]
    if time_source not in TIME_SOURCES:
        raise RecordingError(f"invalid value for the 'time_source' parameter: expected one of {', '.join(TIME_SOURCES)}, but got {time_source!r}")
    source = str(path)
    idx = open_index(path)
    idx.validate_crcs = bool(validate_crcs)
    meta = _read_metadata(idx) if idx.indexed else {}
    t0 = meta.get("start_time_ns", idx.start_log_ns)
    log_range = None
    if idx.indexed and t0 is not None and (start is not None or end is not None):
        lo = t0 + int((start or 0.0) * 1e9) - _RANGE_MARGIN_NS
        hi = t0 + int(end * 1e9) + _RANGE_MARGIN_NS if end is not None else 2**63 - 1
        log_range = (lo, hi)
    is_json = any(c.message_encoding == "json" for c in idx.channels.values())
    if columns and idx.channels and not is_json:
        raise RecordingError(f"{source}: a column mapping applies to CSV, Parquet and JSON-channel MCAP files, "
                             "not to ROS 2 topics (name those with --force-topic/--pose-topic)")
    if idx.indexed and not is_json:
        roles = _all_roles(idx, force_topic, pose_topic, joint_topic, phase_topic)
        want = {cid: role for role, ids in roles.items() for cid in ids}
        streams, strings = _decode_ros2(idx, want, log_range)
    elif idx.indexed:
        json_msgs = _decode_json(idx, log_range, columns or {})
    else:  # scan: decode every candidate channel, choose topics afterwards
        want: dict[int, str] = {}
        streams, strings = _decode_ros2(idx, want, None)
        is_json = any(c.message_encoding == "json" for c in idx.channels.values())
        if is_json:
            json_msgs = _decode_json(idx, None, columns or {})
        else:
            if not idx.channels:
                raise RecordingError(f"{source}: no channels found (empty or corrupt MCAP file)")
            roles = _all_roles(idx, force_topic, pose_topic, joint_topic, phase_topic)
        meta = _read_metadata(idx)
        t0 = meta.get("start_time_ns", t0)
    if idx.truncated:
        warnings.warn(f"{source}: file is truncated ({idx.truncated}); recovered the messages before the cut",
                      TruncatedFileWarning, stacklevel=2)
    if is_json:
        stamps_f, force, stamps_p, pos, joints, markers = _assemble_json(idx, json_msgs, columns or {}, t0, source,
                                                                         use_log=time_source == "log")
    else:
        pick = 0 if time_source == "header" else 1
        f_stamp, f_log, force = streams.get(roles["force"], 3)
        p_stamp, p_log, pos = streams.get(roles["pose"], 3)
        stamps_f, stamps_p = (f_stamp, p_stamp) if pick == 0 else (f_log, p_log)
        joints = None
        if roles["joint"]:
            j_stamp, j_log, q = streams.get(roles["joint"], 0)
            if q.size:
                joints = (j_stamp if pick == 0 else j_log, q)
        markers = [m for cid in roles["phase"] for m in strings.get(cid, [])]
    if stamps_f.size == 0:
        raise RecordingError(f"{source}: the force topic has no messages" + (" in the time range" if log_range else ""))
    if stamps_p.size == 0:
        raise RecordingError(f"{source}: the position topic has no messages" + (" in the time range" if log_range else ""))
    if t0 is None:
        t0 = int(min(stamps_f.min(), stamps_p.min()))
    stamps_f, force = _clean_times("force", stamps_f, force, source=source)
    stamps_p, pos = _clean_times("position", stamps_p, pos, source=source)
    if pos.shape[1] > 2 and pos.shape[0]:
        zr = float(np.ptp(pos[:, 2]))
        if zr > planar_tol:
            raise RecordingError(f"{source}: the handle position is not planar: z varies by {1e3 * zr:.3g} mm "
                                 f"(more than {1e3 * planar_tol:g} mm)")
    keep = (stamps_f >= stamps_p[0]) & (stamps_f <= stamps_p[-1])
    if start is not None:
        keep &= stamps_f >= t0 + int(round(start * 1e9))
    if end is not None:
        keep &= stamps_f <= t0 + int(round(end * 1e9))
    if keep.sum() < 2:
        raise RecordingError(f"{source}: fewer than 2 force samples overlap the position stream" +
                             (" in the time range" if start is not None or end is not None else ""))
    stamps_f, force = stamps_f[keep], force[keep]
    rel_f = (stamps_f - t0).astype(float)
    rel_p = (stamps_p - t0).astype(float)
    position = np.column_stack([np.interp(rel_f, rel_p, pos[:, k]) for k in range(2)])
    joint_angles = None
    if joints is not None:
        jt, q = _clean_times("joint", joints[0], joints[1], source=source)
        rel_j = (jt - t0).astype(float)
        joint_angles = np.column_stack([np.interp(rel_f, rel_j, q[:, k]) for k in range(q.shape[1])])
    phase = _phase_labels(stamps_f, markers, source) if markers else None
    if phase is not None and start is not None:
        phase, _ = drop_leading_partial(phase)
    if phase is not None:
        phase, _ = drop_trailing_partial(phase, source=source, t=rel_f / 1e9)
    meta = dict(meta)
    sign = force_sign if force_sign is not None else meta.get("force_sign", 1.0)
    if sign not in (1, -1, 1.0, -1.0):
        raise RecordingError(f"{source}: invalid force_sign {plain(sign)}; expected 1 or -1")
    meta.update(source=source, force_sign=1.0 if force_sign is None else float(sign), start_time_ns=int(t0),
                time_source=time_source if not is_json else "json", units={"t": "s", "position": "m", "force": "N"})
    try:
        return Recording(t=rel_f / 1e9, position=position, force=float(sign) * force[:, :2],
                         joint_angles=joint_angles, phase=phase, metadata=meta)
    except RecordingError as exc:
        raise RecordingError(f"{source}: {exc}") from None


def _assemble_json(idx: McapIndex, msgs, columns: dict[str, str], t0, source: str, *, use_log: bool = False):
    name = lambda k: columns.get(k, k)  # noqa: E731
    roles: dict[str, list[int]] = {"force": [], "pose": [], "joint": [], "phase": []}
    for cid in msgs:
        fields = _json_fields(idx, cid) or (set(msgs[cid][0][1]) if msgs[cid] else set())
        if {name("fx"), name("fy")} <= fields:
            roles["force"].append(cid)
        elif {name("x"), name("y")} <= fields:
            roles["pose"].append(cid)
        elif name("q") in fields:
            roles["joint"].append(cid)
        elif name("phase") in fields:
            roles["phase"].append(cid)
    for role in ("force", "pose"):
        if len(roles[role]) != 1:
            found = "no" if not roles[role] else "several"
            want = "fx, fy" if role == "force" else "x, y"
            raise RecordingError(f"{source}: {found} JSON channel with fields {want} for the {role}; "
                                 f"topics are: {_topics_text(idx)} (map field names with --columns)")
    base = t0

    def times(items):
        nonlocal base
        if base is None:
            base = min(lt for lt, _ in items)
        return np.array([int(base) + int(round(1e9 * float(o[name("t")]))) if name("t") in o and not use_log else lt
                         for lt, o in items],
                        dtype=np.int64)

    def numbers(items, keys, role):
        try:
            return np.array([[float(o.get(name(k), 0.0)) for k in keys] for _, o in items], dtype=float)
        except (TypeError, ValueError):
            raise RecordingError(f"{source}: the {role} channel has a non-numeric {'/'.join(keys)} field") from None

    f_items, p_items = msgs[roles["force"][0]], msgs[roles["pose"][0]]
    sf, force = times(f_items), numbers(f_items, ("fx", "fy", "fz"), "force")
    sp, pos = times(p_items), numbers(p_items, ("x", "y", "z"), "position")
    joints = None
    if len(roles["joint"]) == 1:
        j_items = msgs[roles["joint"][0]]
        try:
            q = np.array([[float(v) for v in o[name("q")]] for _, o in j_items], dtype=float)
        except (TypeError, ValueError, KeyError):
            raise RecordingError(f"{source}: the joint channel's 'q' must be a list of numbers of one length") from None
        joints = (times(j_items), q)
    markers = []
    if len(roles["phase"]) == 1:
        ph = msgs[roles["phase"][0]]
        markers = list(zip(times(ph).tolist(), [str(o[name("phase")]) for _, o in ph]))
    return sf, force, sp, pos, joints, markers

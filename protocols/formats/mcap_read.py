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

from ..errors import DataWarning, RecordingError, TruncatedFileWarning
from ..metadata import validate_metadata
from .mcap_scan import McapIndex, iter_chunks, message_fields, open_index
from ..recording import Recording
from .tf import TF_TYPE
from .streams import Streams, assemble, select_topic, topics_text
from .ros2_cdr import FORCE_TYPE, JOINT_TYPE, POSE_TYPES, STRING_TYPE
from .ros2_decode import ChannelBuffers, cdr_frame_id, decode_batch, streams_of

__all__ = ["read_mcap", "mcap_streams", "TIME_SOURCES", "METADATA_NAME", "cdr_frame_id"]

TIME_SOURCES = ("header", "log")
METADATA_NAME = "springlike"
_ROLES = {"force": (FORCE_TYPE,), "pose": POSE_TYPES, "joint": (JOINT_TYPE,), "phase": (STRING_TYPE,)}
_RANGE_MARGIN_NS = 1_000_000_000  # header stamps may lead or lag log time; 1 s is ample


def _table(idx: McapIndex) -> dict[int, tuple[str, str]]:
    """Each channel's (topic, message type); a channel without a schema shows its encoding."""
    return {c.id: (c.topic, idx.schemas[c.schema_id].name if c.schema_id in idx.schemas else c.message_encoding)
            for c in idx.channels.values()}


def _topics_text(idx: McapIndex) -> str:
    return topics_text(_table(idx))


def _all_roles(idx: McapIndex, force_topic, pose_topic, joint_topic, phase_topic,
               required=("force", "pose")) -> dict[str, list[int]]:
    """Channel ids of the force and pose topics (required) and of the joint and phase topics (optional)."""
    named = {"force": force_topic, "pose": pose_topic, "joint": joint_topic, "phase": phase_topic}
    table = _table(idx)
    return {role: select_topic(table, str(idx.path), role, _ROLES[role], named[role], role in required)
            for role in _ROLES}


def _generic_decoder(schema):
    from mcap_ros2.decoder import DecoderFactory

    return DecoderFactory().decoder_for("cdr", schema)


def _tf_channels(idx: McapIndex) -> list[int]:
    return [c.id for c in idx.channels.values()
            if c.schema_id in idx.schemas and idx.schemas[c.schema_id].name == TF_TYPE]


def _decode_ros2(idx: McapIndex, want: dict[int, str], log_range, tf: bool = False, *, pick: int = 0,
                 force_width: int = 3) -> tuple[ChannelBuffers, dict[int, list]]:
    counts = idx.channel_counts if log_range is None else None  # exact sizes for a whole-file read
    streams, strings = ChannelBuffers(str(idx.path), pick=pick, counts=counts), {}
    decoders: dict[int, Any] = {}
    for chunk in iter_chunks(idx, log_range if "tf" not in want.values() else None):
        for cid, offs in chunk.offsets.items():
            if not idx.indexed:
                want.update(_ros2_roles(idx, [cid]))
                if tf and cid in _tf_channels(idx):
                    want[cid] = "tf"
            role = want.get(cid)
            if role is None or offs.size == 0:
                continue
            log_t, data, size = message_fields(chunk.buf, offs)

            def decoder(cid=cid):
                if cid not in decoders:
                    decoders[cid] = _generic_decoder(idx.schemas[idx.channels[cid].schema_id])
                return decoders[cid]

            decode_batch(streams, strings, cid, role, chunk.buf, data, size, log_t, decoder, source=str(idx.path),
                         force_width=force_width, static=idx.channels[cid].topic.endswith("tf_static"))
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


def read_mcap(path: str | os.PathLike, *, force_topic: str | None = None, pose_topic: str | None = None,
              joint_topic: str | None = None, phase_topic: str | None = None, time_source: str = "header",
              start: float | None = None, end: float | None = None, force_sign: float | None = None,
              columns: dict[str, str] | None = None, planar_tol: float = 1e-3,
              validate_crcs: bool = True, units: dict[str, str] | None = None,
              pose_frame: tuple[str, str] | None = None, dof: int | None = None) -> Recording:
    """Read an MCAP recording (ROS 2 profile or JSON channels) into a Recording.

    The degrees of freedom are the axes that moved by more than `planar_tol` (x; x, y; x, y, z), the
    `dof` the file's springlike metadata names, or `dof` (1, 2 or 3), which may not drop an axis that moved.

    Parameters
    ----------
    path : path-like
        The .mcap file.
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
    units : dict, optional
        The messages' units, e.g. ``{"position": "mm"}``; ROS messages are SI (REP 103), so a
        disagreement warns.
    pose_frame : (parent, child), optional
        Take the handle position from TF: the child frame's origin in the parent (see `protocols.formats.tf`).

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
    streams = mcap_streams(path, force_topic=force_topic, pose_topic=pose_topic, joint_topic=joint_topic,
                           phase_topic=phase_topic, time_source=time_source, start=start, end=end, columns=columns,
                           validate_crcs=validate_crcs, pose_frame=pose_frame)
    return assemble(streams, start=start, end=end, force_sign=force_sign, planar_tol=planar_tol, units=units,
                    pose_frame=pose_frame, ranged_read=start is not None or end is not None, dof=dof)


def mcap_streams(path: str | os.PathLike, **options) -> Streams:
    """The decoded messages of one MCAP file (the options of `read_mcap` that select and decode)."""
    try:
        return _mcap_streams(path, **options)
    except RecordingError:
        raise
    except (McapError, struct.error, IndexError, KeyError, ValueError, UnicodeDecodeError, OverflowError,
            EOFError, AttributeError) as exc:  # a damaged file can break any layer of the decoding
        raise RecordingError(f"{path}: corrupt MCAP file ({type(exc).__name__}: {exc})") from None


def _mcap_streams(path: str | os.PathLike, *, force_topic: str | None = None, pose_topic: str | None = None,
                  joint_topic: str | None = None, phase_topic: str | None = None, time_source: str = "header",
                  start: float | None = None, end: float | None = None, columns: dict[str, str] | None = None,
                  validate_crcs: bool = True, pose_frame: tuple[str, str] | None = None) -> Streams:
    path = Path(path)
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
    if pose_frame is not None and is_json:
        raise RecordingError(f"{source}: --pose-frame reads /tf, which JSON-channel files do not have")
    required = ("force",) if pose_frame is not None else ("force", "pose")
    pick = 0 if time_source == "header" else 1
    force_width = 3  # fx, fy, fz: the degrees of freedom are settled by what the position does (`assemble`)
    if idx.indexed and not is_json:
        roles = _all_roles(idx, force_topic, pose_topic, joint_topic, phase_topic, required)
        want = {cid: role for role, ids in roles.items() for cid in ids}
        if pose_frame is not None:
            want.update({cid: "tf" for cid in _tf_channels(idx)})
        streams, strings = _decode_ros2(idx, want, log_range, pick=pick, force_width=force_width)
    elif idx.indexed:
        json_msgs = _decode_json(idx, log_range, columns or {})
    else:  # scan: decode every candidate channel, choose topics afterwards
        want: dict[int, str] = {}
        streams, strings = _decode_ros2(idx, want, None, tf=pose_frame is not None, pick=pick,
                                        force_width=force_width)
        is_json = any(c.message_encoding == "json" for c in idx.channels.values())
        if is_json:
            json_msgs = _decode_json(idx, None, columns or {})
        else:
            if not idx.channels:
                raise RecordingError(f"{source}: no channels found (empty or corrupt MCAP file)")
            roles = _all_roles(idx, force_topic, pose_topic, joint_topic, phase_topic, required)
        meta = _read_metadata(idx)
        t0 = meta.get("start_time_ns", t0)
    if idx.damaged_summary:
        warnings.warn(f"{source}: {idx.damaged_summary}; read the file by a linear scan instead", DataWarning,
                      stacklevel=3)
    if idx.truncated:
        warnings.warn(f"{source}: file is truncated ({idx.truncated}); recovered the messages before the cut",
                      TruncatedFileWarning, stacklevel=3)
    if is_json:
        stamps_f, force, stamps_p, pos, joints, markers = _assemble_json(idx, json_msgs, columns or {}, t0, source,
                                                                         use_log=time_source == "log")
        return Streams(source=source, force_t=stamps_f, force=force, pose_t=stamps_p, pose=pos, joints=joints,
                       markers=markers, meta=meta, t0=t0, time_source="json", declared_units={})
    return streams_of(streams, roles, strings, source=source, meta=meta, t0=t0, time_source=time_source,
                      force_width=force_width, pose_frame=pose_frame)


def _assemble_json(idx: McapIndex, msgs, columns: dict[str, str], t0, source: str, *, use_log: bool = False):
    name = lambda k: columns.get(k, k)  # noqa: E731
    roles: dict[str, list[int]] = {"force": [], "pose": [], "joint": [], "phase": []}
    for cid in msgs:
        fields = _json_fields(idx, cid) or (set(msgs[cid][0][1]) if msgs[cid] else set())
        if name("fx") in fields:
            roles["force"].append(cid)
        elif name("x") in fields:
            roles["pose"].append(cid)
        elif name("q") in fields:
            roles["joint"].append(cid)
        elif name("phase") in fields:
            roles["phase"].append(cid)
    for role in ("force", "pose"):
        if len(roles[role]) != 1:
            found = "no" if not roles[role] else "several"
            want = "fx (fy, fz)" if role == "force" else "x (y, z)"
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

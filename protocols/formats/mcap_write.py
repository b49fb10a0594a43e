"""Write recordings as MCAP: the ROS 2 profile (CDR) or JSON channels.

ROS 2 topics: ``/handle/force`` (geometry_msgs/msg/WrenchStamped, the force
the hand exerts, N), ``/handle/pose`` (geometry_msgs/msg/PoseStamped, m),
``/joint_states`` (sensor_msgs/msg/JointState, rad, when the recording has
joint angles) and ``/phase`` (std_msgs/msg/String, one message at each phase
change). JSON topics carry ``{"t", "fx", "fy"}``, ``{"t", "x", "y"}``,
``{"t", "q"}`` and ``{"t", "phase"}`` with jsonschema schemas. The
recording's metadata (ground truth included) and its start time go into an
MCAP metadata record named ``springlike`` as JSON text. Payloads are built
with numpy for all messages at once; the file is written atomically.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, IndexType, Writer

from ..atomic import atomic_path
from ..errors import RecordingError
from ..jsonutil import to_jsonable
from .mcap_read import METADATA_NAME
from ..recording import Recording
from .ros2_cdr import FORCE_TYPE, JOINT_TYPE, MSGDEFS, STRING_TYPE, encode_joint_state, encode_stamped, encode_string

__all__ = ["write_mcap", "PROFILES", "DEFAULT_START_NS"]

PROFILES = ("ros2", "json")
#: Absolute time of t = 0 when the recording's metadata has no ``start_time_ns`` (2023-11-14T22:13:20Z).
DEFAULT_START_NS = 1_700_000_000 * 1_000_000_000
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def _phase_changes(recording: Recording, stamps: np.ndarray) -> list[tuple[int, str]]:
    if recording.phase is None:
        return []
    ph = recording.phase
    change = np.flatnonzero(np.concatenate([[True], ph[1:] != ph[:-1]]))
    return [(int(stamps[i]), str(ph[i])) for i in change]


def write_mcap(recording: Recording, path: str | os.PathLike, *, profile: str = "ros2", force: bool = False,
               compression: str = "zstd", chunk_size: int = 1 << 20, frame_id: str = "handle",
               chunked: bool = True, indexed: bool = True) -> Path:
    """Write `recording` to an MCAP file.

    Parameters
    ----------
    recording : Recording
    path : path-like
    profile : {'ros2', 'json'}
    force : bool
        Overwrite an existing file.
    compression : {'zstd', 'lz4', 'none'}
    chunk_size : int
        Target uncompressed chunk size, bytes.
    frame_id : str
        Header frame of the ROS 2 messages.
    chunked, indexed : bool
        Write chunks, and message/chunk indexes and a summary (both default True;
        False gives the files of simpler recorders, which readers must scan).
    """
    if profile not in PROFILES:
        raise RecordingError(f"invalid value for the 'profile' parameter: expected one of {', '.join(PROFILES)}, but got {profile!r}")
    if compression not in _COMPRESSION:
        raise RecordingError(f"invalid value for the 'compression' parameter: expected one of {', '.join(_COMPRESSION)}, but got {compression!r}")
    meta = {k: v for k, v in recording.metadata.items() if k not in ("source", "time_source")}
    start_ns = int(meta.get("start_time_ns", DEFAULT_START_NS))
    meta["start_time_ns"] = start_ns
    meta["force_sign"] = 1.0
    meta["dof"] = recording.dof  # read back as written, even when an axis stayed still
    stamps = start_ns + np.round(recording.t * 1e9).astype(np.int64)
    with atomic_path(path, force=force) as tmp, open(tmp, "wb") as f:
        options = {} if indexed else {"index_types": IndexType.NONE, "repeat_channels": False, "repeat_schemas": False,
                                      "use_statistics": False, "use_summary_offsets": False}
        writer = Writer(f, chunk_size=chunk_size, compression=_COMPRESSION[compression], use_chunking=chunked,
                        **options)
        writer.start(profile="ros2" if profile == "ros2" else "", library="springlike")
        writer.add_metadata(METADATA_NAME, {"json": json.dumps(to_jsonable(meta))})
        if profile == "ros2":
            _write_ros2(writer, recording, stamps, frame_id)
        else:
            _write_json(writer, recording, stamps, start_ns)
        writer.finish()
    return Path(path)


def _channel(writer: Writer, topic: str, type_name: str, encoding: str, schema: bytes, message_encoding: str) -> int:
    sid = writer.register_schema(type_name, encoding, schema)
    return writer.register_channel(topic=topic, message_encoding=message_encoding, schema_id=sid)


def _write_ros2(writer: Writer, rec: Recording, stamps: np.ndarray, frame_id: str) -> None:
    ros = lambda topic, t: _channel(writer, topic, t, "ros2msg", MSGDEFS[t].encode(), "cdr")  # noqa: E731
    force_ch = ros("/handle/force", FORCE_TYPE)
    pose_ch = ros("/handle/pose", "geometry_msgs/msg/PoseStamped")
    n, d = rec.n_samples, rec.dof
    wrench = np.zeros((n, 6))
    wrench[:, :d] = rec.force
    f_bytes, f_size = encode_stamped(stamps, wrench, frame_id)
    pose = np.zeros((n, 7))
    pose[:, :d] = rec.position
    pose[:, 6] = 1.0  # identity orientation
    p_bytes, p_size = encode_stamped(stamps, pose, frame_id)
    joint_ch = ros("/joint_states", JOINT_TYPE) if rec.joint_angles is not None else None
    names = [f"q{j + 1}" for j in range(rec.joint_angles.shape[1])] if joint_ch is not None else []
    markers = _phase_changes(rec, stamps)
    phase_ch = ros("/phase", STRING_TYPE) if markers else None
    marker_at = dict(markers)
    add = writer.add_message
    for i in range(n):
        t = int(stamps[i])
        if phase_ch is not None and t in marker_at:
            add(phase_ch, log_time=t, data=encode_string(marker_at[t]), publish_time=t, sequence=i)
        add(force_ch, log_time=t, data=f_bytes[i * f_size : (i + 1) * f_size], publish_time=t, sequence=i)
        add(pose_ch, log_time=t, data=p_bytes[i * p_size : (i + 1) * p_size], publish_time=t, sequence=i)
        if joint_ch is not None:
            add(joint_ch, log_time=t, data=encode_joint_state(t, rec.joint_angles[i], names, frame_id),
                publish_time=t, sequence=i)


def _schema(title: str, props: dict) -> bytes:
    return json.dumps({"title": title, "type": "object", "properties": props}).encode()


def _write_json(writer: Writer, rec: Recording, stamps: np.ndarray, start_ns: int) -> None:
    num = {"type": "number"}
    js = lambda topic, title, props: _channel(writer, topic, title, "jsonschema", _schema(title, props), "json")  # noqa: E731
    d = rec.dof
    f_names, p_names = ("fx", "fy", "fz")[:d], ("x", "y", "z")[:d]
    force_ch = js("/handle/force", "springlike.Force", {"t": num, **{k: num for k in f_names}})
    pose_ch = js("/handle/position", "springlike.Position", {"t": num, **{k: num for k in p_names}})
    joint_ch = (js("/joints", "springlike.Joints", {"t": num, "q": {"type": "array", "items": num}})
                if rec.joint_angles is not None else None)
    markers = _phase_changes(rec, stamps)
    phase_ch = js("/phase", "springlike.Phase", {"t": num, "phase": {"type": "string"}}) if markers else None
    marker_at = dict(markers)
    t_rel = (stamps - start_ns) / 1e9
    for i in range(rec.n_samples):
        t = int(stamps[i])
        tr = float(t_rel[i])
        if phase_ch is not None and t in marker_at:
            writer.add_message(phase_ch, log_time=t, publish_time=t, sequence=i,
                               data=json.dumps({"t": tr, "phase": marker_at[t]}).encode())
        writer.add_message(force_ch, log_time=t, publish_time=t, sequence=i, data=json.dumps(
            {"t": tr, **{k: float(rec.force[i, j]) for j, k in enumerate(f_names)}}).encode())
        writer.add_message(pose_ch, log_time=t, publish_time=t, sequence=i, data=json.dumps(
            {"t": tr, **{k: float(rec.position[i, j]) for j, k in enumerate(p_names)}}).encode())
        if joint_ch is not None:
            writer.add_message(joint_ch, log_time=t, publish_time=t, sequence=i,
                               data=json.dumps({"t": tr, "q": rec.joint_angles[i].tolist()}).encode())

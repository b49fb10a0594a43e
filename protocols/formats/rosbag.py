"""ROS bags other than a single MCAP file: rosbag2 folders (MCAP or sqlite3 storage, split or not) and ROS 1.

- A rosbag2 folder is read in the order its ``metadata.yaml`` lists the files
  (``ros2 bag record --max-bag-size`` writes several). With MCAP storage each
  file goes through springlike's own MCAP reader (the fast path); with sqlite3
  storage (``.db3``, the default before Iron) through `sqlite_bag` (the
  standard library's sqlite3 and the same numpy CDR gathers). A folder
  without ``metadata.yaml`` is accepted when it holds one .mcap file.
- A single ``.db3`` file goes through `sqlite_bag` too; a ROS 1 ``.bag``
  through rosbags' AnyReader.

For ROS 1, through rosbags the raw payloads of the force and pose topics are gathered
into one buffer per topic and decoded by numpy gathers, as the MCAP fast path
does (little-endian CDR for ROS 2; for ROS 1 a header ``uint32 seq, uint32
sec, uint32 nsec, string frame_id`` without padding, then float64s);
JointState, String and TFMessage go through rosbags' deserializer. Topic
selection, options and errors are those of the MCAP reader, and the bag's
metadata comes from a sidecar JSON with the bag's stem, when there is one.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..jsonutil import read_sidecar
from ..recording import Recording
from .mcap_read import TIME_SOURCES, cdr_frame_id, mcap_streams
from .mcap_scan import gather
from .ros2_cdr import FORCE_TYPE, JOINT_TYPE, POSE_TYPES, STRING_TYPE, decode_stamped
from .sqlite_bag import sqlite_streams
from .streams import Streams, assemble, merge_streams, select_topic
from .tf import TF_TYPE, TransformBuffer

__all__ = ["read_bag", "bag_files"]

_ROLES = {"force": (FORCE_TYPE,), "pose": POSE_TYPES, "joint": (JOINT_TYPE,), "phase": (STRING_TYPE,)}
_MARGIN_NS = 1_000_000_000


def bag_files(folder: Path) -> tuple[str, list[Path], int | None]:
    """(storage identifier, files in recording order, starting time ns or None) of a rosbag2 folder, from its
    metadata.yaml."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    meta_path = folder / "metadata.yaml"
    try:
        info = YAML(typ="safe").load(meta_path.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        storage = str(info["storage_identifier"])
        files = [folder / str(p) for p in info["relative_file_paths"]]
        starting = (info.get("starting_time") or {}).get("nanoseconds_since_epoch")
        start_ns = int(starting) if isinstance(starting, int) and info.get("message_count") else None
    except (OSError, YAMLError, KeyError, TypeError, UnicodeDecodeError, AttributeError) as exc:
        raise RecordingError(f"{meta_path}: not a readable rosbag2 metadata.yaml ({type(exc).__name__}: {exc})") from None
    if not files:
        raise RecordingError(f"{meta_path}: lists no storage files")
    missing = [p.name for p in files if not p.is_file()]
    if missing:
        raise RecordingError(f"{folder}: metadata.yaml lists {', '.join(missing)}, which the folder does not hold")
    return storage, files, start_ns


def read_bag(path: str | os.PathLike, *, force_topic: str | None = None, pose_topic: str | None = None,
             joint_topic: str | None = None, phase_topic: str | None = None, time_source: str = "header",
             start: float | None = None, end: float | None = None, force_sign: float | None = None,
             planar_tol: float = 1e-3, validate_crcs: bool = True, units: dict[str, str] | None = None,
             pose_frame: tuple[str, str] | None = None, dof: int | None = None) -> Recording:
    """Read a rosbag2 folder, a ``.db3`` file or a ROS 1 ``.bag`` (parameters as for `read_mcap`)."""
    path = Path(path)
    if time_source not in TIME_SOURCES:
        raise RecordingError(f"invalid value for the 'time_source' parameter: expected one of {', '.join(TIME_SOURCES)}, but got {time_source!r}")
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    topics = dict(force_topic=force_topic, pose_topic=pose_topic, joint_topic=joint_topic, phase_topic=phase_topic)
    ranged = start is not None or end is not None
    if path.is_dir():
        start_ns = None
        if (path / "metadata.yaml").is_file():
            storage, files, start_ns = bag_files(path)
        else:
            files = sorted(path.glob("*.mcap"))
            if len(files) != 1:
                raise RecordingError(f"{path}: not a rosbag2 folder: no metadata.yaml, and {len(files)} .mcap files "
                                     "(with several, metadata.yaml gives their order)")
            storage = "mcap"
        if storage == "mcap":
            parts = [mcap_streams(f, time_source=time_source, validate_crcs=validate_crcs, pose_frame=pose_frame,
                                  start=start if len(files) == 1 else None, end=end if len(files) == 1 else None,
                                  **topics) for f in files]
            streams = merge_streams(parts, str(path)) if len(parts) > 1 else parts[0]
            if len(parts) > 1:
                streams.meta = parts[0].meta or read_sidecar(path)
        elif storage == "sqlite3":
            streams = sqlite_streams(files, source=str(path), start_ns=start_ns, time_source=time_source, start=start,
                                     end=end, pose_frame=pose_frame, sidecar=path, **topics)
        else:
            raise RecordingError(f"{path}: rosbag2 storage {storage!r} is not supported; expected mcap or sqlite3")
    elif path.suffix.lower() == ".db3":
        streams = sqlite_streams([path], source=str(path), time_source=time_source, start=start, end=end,
                                 pose_frame=pose_frame, **topics)
    else:
        streams = _any_streams(path, time_source, start, end, pose_frame, **topics)
    return assemble(streams, start=start, end=end, force_sign=force_sign, planar_tol=planar_tol, units=units,
                    pose_frame=pose_frame, ranged_read=ranged, dof=dof)


def _open_any(path: Path):
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag1 import ReaderError as Ros1Error
    from rosbags.rosbag2 import ReaderError as Ros2Error

    kind = "ROS 1 bag" if path.suffix == ".bag" else "rosbag2"
    try:
        reader = AnyReader([path])
        reader.open()
    except sqlite3.DatabaseError as exc:
        raise RecordingError(f"{path}: corrupt sqlite3 database ({exc})") from None
    except (AnyReaderError, Ros1Error, Ros2Error, OSError, ValueError, KeyError, IndexError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if "database" in text.lower() or "sqlite" in text.lower():
            raise RecordingError(f"{path}: corrupt sqlite3 database ({text})") from None
        raise RecordingError(f"{path}: not a readable {kind} ({text})") from None
    return reader


def _any_streams(path: Path, time_source: str, start, end, pose_frame, **topics) -> Streams:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Ros1Error
    from rosbags.rosbag2 import ReaderError as Ros2Error

    reader = _open_any(path)
    try:
        return _collect(reader, path, time_source, start, end, pose_frame, **topics)
    except RecordingError:
        raise
    except sqlite3.DatabaseError as exc:
        raise RecordingError(f"{path}: corrupt sqlite3 database ({exc})") from None
    except (AnyReaderError, Ros1Error, Ros2Error, ValueError, KeyError, IndexError, AssertionError, EOFError) as exc:
        raise RecordingError(f"{path}: corrupt bag (a message cannot be decoded: {type(exc).__name__})") from None
    finally:
        reader.close()


def _collect(reader, path: Path, time_source: str, start, end, pose_frame, *, force_topic, pose_topic,
             joint_topic, phase_topic) -> Streams:
    source = str(path)
    ros1 = path.suffix == ".bag"
    conns = {i: c for i, c in enumerate(reader.connections)}
    table = {i: (c.topic, c.msgtype) for i, c in conns.items()}
    named = {"force": force_topic, "pose": pose_topic, "joint": joint_topic, "phase": phase_topic}
    required = ("force",) if pose_frame is not None else ("force", "pose")
    roles = {role: select_topic(table, source, role, _ROLES[role], named[role], role in required) for role in _ROLES}
    if pose_frame is not None:
        roles["pose"] = []
        roles["tf"] = [i for i, c in conns.items() if c.msgtype == TF_TYPE]
    role_of = {i: role for role, ids in roles.items() for i in ids}
    t0 = int(reader.start_time)
    lo = hi = None
    if start is not None and pose_frame is None:
        lo = t0 + int(start * 1e9) - _MARGIN_NS
    if end is not None and pose_frame is None:
        hi = t0 + int(end * 1e9) + _MARGIN_NS
    raw: dict[int, list[bytes]] = {i: [] for i in role_of}
    logt: dict[int, list[int]] = {i: [] for i in role_of}
    wanted = [conns[i] for i in role_of]
    index = {id(c): i for i, c in conns.items()}
    for conn, stamp, data in reader.messages(connections=wanted, start=lo, stop=hi):
        i = index[id(conn)]
        raw[i].append(data)
        logt[i].append(stamp)
    out = Streams(source=source, force_t=np.zeros(0, np.int64), force=np.zeros((0, 3)), meta=read_sidecar(path),
                  t0=t0, time_source=time_source)
    pick_log = time_source == "log"

    def stamped(ids):
        parts = [_decode_stamped_raw(raw[i], ros1) for i in ids if raw[i]]
        if not parts:
            return np.zeros(0, np.int64), np.zeros((0, 3)), ""
        st = np.concatenate([np.asarray(logt[i], np.int64) for i in ids if raw[i]]) if pick_log \
            else np.concatenate([p[0] for p in parts])
        bad = sum(int((~p[2]).sum()) for p in parts)
        if bad:
            raise RecordingError(f"{source}: {bad} messages of {table[ids[0]][0]!r} are shorter than their type")
        return st, np.concatenate([p[1] for p in parts]), parts[0][3]

    out.force_t, out.force, out.force_frame = stamped(roles["force"])
    if roles["pose"]:
        out.pose_t, out.pose, _ = stamped(roles["pose"])
    for i in roles["joint"]:
        msgs = [reader.deserialize(d, conns[i].msgtype) for d in raw[i]]
        if msgs:
            widths = {len(m.position) for m in msgs}
            if len(widths) != 1:
                raise RecordingError(f"{source}: JointState messages carry different numbers of joints {sorted(widths)}")
            st = np.asarray(logt[i], np.int64) if pick_log else np.array(
                [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs], np.int64)
            out.joints = (st, np.array([np.asarray(m.position, float) for m in msgs]))
    for i in roles["phase"]:
        out.markers += [(int(lt), str(reader.deserialize(d, conns[i].msgtype).data)) for d, lt in zip(raw[i], logt[i])]
    if pose_frame is not None:
        out.transforms = TransformBuffer(source)
        for i in roles["tf"]:
            static = conns[i].topic.endswith("tf_static")
            for d in raw[i]:
                out.transforms.add_message(reader.deserialize(d, TF_TYPE), static)
        if not out.transforms:
            raise RecordingError(f"{source}: --pose-frame needs /tf or /tf_static messages, and the bag has none")
    return out


def _decode_stamped_raw(payloads: list[bytes], ros1: bool):
    """(stamps ns, first 3 float64 after the header, ok mask, frame_id of the first) of stamped messages."""
    size = np.fromiter((len(p) for p in payloads), np.int64, len(payloads))
    data = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(np.int64)
    buf = np.frombuffer(b"".join(payloads), np.uint8)
    if not ros1:
        stamps, values, ok = decode_stamped(buf, data, size, 3)
        return stamps, values, ok, cdr_frame_id(buf, 0, int(size[0]))
    ok = size >= 16
    safe = np.where(ok, data, 0)
    flen = gather(buf, safe + 12, "<u4").astype(np.int64)
    ok &= size >= 16 + flen + 24
    pos = np.where(ok, data + 16 + flen, 0)
    sec = gather(buf, safe + 4, "<u4").astype(np.int64)
    nsec = gather(buf, safe + 8, "<u4").astype(np.int64)
    values = gather(buf, pos, "<f8", 3).reshape(-1, 3)
    first = payloads[0]
    n = int(np.frombuffer(first[12:16], "<u4")[0]) if len(first) >= 16 else 0
    return sec * 1_000_000_000 + nsec, values, ok, first[16 : 16 + n].decode(errors="replace")

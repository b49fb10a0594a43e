"""rosbag2 sqlite3 storage (``.db3``, split or not), read with the standard library's sqlite3.

A ``.db3`` file holds a ``topics`` table (id, name, type, serialization format) and a ``messages`` table
(topic id, log timestamp ns, CDR payload). Each wanted topic is read with one aggregate query per range of
ids, in which SQLite concatenates the payloads into one blob (`_blocks`), and decoded by the numpy gathers of
the MCAP path (`ros2_decode.decode_batch`), so no Python work is done per message for the force and pose
streams and only a block of payloads is held at a time. Message types need no definitions for the
fixed-layout messages; the others (TF, a JointState whose layout varies) are deserialized by rosbags with
the bag's own definitions when it carries them, else the standard ROS 2 (Humble) type store. A split bag's
files are read in the order metadata.yaml lists them, as one recording.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RecordingError, shown
from ..jsonutil import read_sidecar
from .ros2_cdr import FORCE_TYPE, JOINT_TYPE, POSE_TYPES, STRING_TYPE
from .ros2_decode import ChannelBuffers, decode_batch, streams_of
from .streams import Streams, select_topic
from .tf import TF_TYPE

__all__ = ["sqlite_streams"]

_ROLES = {"force": (FORCE_TYPE,), "pose": POSE_TYPES, "joint": (JOINT_TYPE,), "phase": (STRING_TYPE,)}
_MARGIN_NS = 1_000_000_000  # header stamps may lead or lag log time; 1 s is ample
_BLOCK = 65536  # rows fetched at a time


def _connect(path: Path) -> sqlite3.Connection:
    try:
        conn = sqlite3.connect(f"{path.absolute().as_uri()}?mode=ro&immutable=1", uri=True)
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.DatabaseError as exc:
        raise RecordingError(f"{shown(path)}: corrupt sqlite3 database ({exc})") from None
    if not {"messages", "topics"} <= tables:
        conn.close()
        raise RecordingError(f"{shown(path)}: not a rosbag2 sqlite3 file (it has no messages and topics tables)")
    return conn


class _TypeStore:
    """rosbags' deserializer for the messages the numpy path does not decode: the bag's own definitions when
    it carries them (schema 4 and later), else the standard ROS 2 Humble types; an unknown type is named."""

    def __init__(self, conns: list[sqlite3.Connection], source: str):
        self._conns, self._source, self._store = conns, source, None

    def decoder(self, msgtype: str, topic: str):
        store = self._typestore()
        if msgtype not in store.types:
            raise RecordingError(f"{self._source}: topic {topic!r} has type {msgtype}, which the bag does not "
                                 "define and the standard ROS 2 types do not hold")
        def decode(raw: bytes):
            try:
                return store.deserialize_cdr(raw, msgtype)
            except Exception as exc:  # noqa: BLE001 - rosbags' errors for a damaged payload are its own
                raise RecordingError(f"{self._source}: a {msgtype} message of {topic!r} cannot be decoded "
                                     f"(damaged: {type(exc).__name__})") from None

        return decode

    def _typestore(self):
        if self._store is None:
            from rosbags.typesys import Stores, get_types_from_msg, get_typestore

            store = get_typestore(Stores.ROS2_HUMBLE)
            for conn in self._conns:
                try:
                    rows = conn.execute("SELECT topic_type, encoding, encoded_message_definition "
                                        "FROM message_definitions").fetchall()
                except sqlite3.DatabaseError:
                    rows = []  # before schema 4: no definitions in the bag
                for name, encoding, text in rows:
                    if encoding == "ros2msg" and text and name not in store.types:
                        try:
                            store.register(get_types_from_msg(text, name))
                        except Exception:  # noqa: BLE001 - a definition rosbags cannot parse: the standard types stay
                            pass
            self._store = store
        return self._store


def _start_ns(conns: list[sqlite3.Connection]) -> int:
    starts = [r[0] for c in conns for r in c.execute("SELECT MIN(timestamp) FROM messages") if r[0] is not None]
    return int(min(starts)) if starts else 0


def sqlite_streams(files: list[Path], *, source: str, start_ns: int | None = None, time_source: str = "header",
                   start: float | None = None, end: float | None = None, pose_frame: tuple[str, str] | None = None,
                   force_topic: str | None = None, pose_topic: str | None = None, joint_topic: str | None = None,
                   phase_topic: str | None = None, sidecar: Path | None = None) -> Streams:
    """The decoded messages of a rosbag2 sqlite3 bag (its `files` in order; `start_ns`, the bag's start from
    metadata.yaml, else its earliest message). Options as for `read_mcap`."""
    conns = [_connect(f) for f in files]
    try:
        return _read(conns, files, source, start_ns, time_source, start, end, pose_frame,
                     dict(force=force_topic, pose=pose_topic, joint=joint_topic, phase=phase_topic), sidecar)
    except sqlite3.DatabaseError as exc:
        raise RecordingError(f"{source}: corrupt sqlite3 database ({exc})") from None
    finally:
        for c in conns:
            c.close()


def _read(conns, files, source, start_ns, time_source, start, end, pose_frame, named, sidecar) -> Streams:
    ids: dict[tuple[str, str], int] = {}  # (topic, type) -> our id, the same across the files of a split bag
    per_file: list[dict[int, tuple[int, str]]] = []  # our id -> (the file's topic id, serialization format)
    for conn in conns:
        local = {}
        for tid, name, msgtype, fmt in conn.execute("SELECT id, name, type, serialization_format FROM topics"):
            cid = ids.setdefault((str(name), str(msgtype)), len(ids))
            local[cid] = (int(tid), str(fmt))
        per_file.append(local)
    table = {cid: key for key, cid in ids.items()}
    required = ("force",) if pose_frame is not None else ("force", "pose")
    roles = {role: select_topic(table, source, role, _ROLES[role], named[role], role in required) for role in _ROLES}
    if pose_frame is not None:
        roles["pose"] = []
        roles["tf"] = [cid for cid, (_, msgtype) in table.items() if msgtype == TF_TYPE]
    want = {cid: role for role, cids in roles.items() for cid in cids}
    t0 = int(start_ns) if start_ns is not None else _start_ns(conns)
    lo = t0 + int(start * 1e9) - _MARGIN_NS if start is not None and pose_frame is None else None
    hi = t0 + int(end * 1e9) + _MARGIN_NS if end is not None and pose_frame is None else None
    pick = 0 if time_source == "header" else 1
    force_width = 3  # fx, fy, fz: the degrees of freedom are settled by what the position does (`assemble`)
    streams, strings = ChannelBuffers(source, pick=pick), {}
    types = _TypeStore(conns, source)
    decoders: dict[int, Any] = {}
    for conn, local in zip(conns, per_file):
        for cid, role in want.items():
            if cid not in local:
                continue
            tid, fmt = local[cid]
            topic, msgtype = table[cid]
            if fmt != "cdr":
                raise RecordingError(f"{source}: topic {topic!r} is serialized as {fmt!r}; expected cdr (ROS 2)")

            def decoder(cid=cid, msgtype=msgtype, topic=topic):
                if cid not in decoders:
                    decoders[cid] = types.decoder(msgtype, topic)
                return decoders[cid]

            for block_t, buf, data, size in _blocks(conn, tid, lo, hi, source):
                decode_batch(streams, strings, cid, role, buf, data, size, block_t, decoder, source=source,
                             force_width=force_width, static=topic.endswith("tf_static"))
    out = streams_of(streams, roles, strings, source=source, meta=read_sidecar(sidecar or files[0]), t0=t0,
                     time_source=time_source, force_width=force_width, pose_frame=pose_frame)
    if pose_frame is not None and not out.transforms:
        raise RecordingError(f"{source}: --pose-frame needs /tf or /tf_static messages, and the bag has none")
    return out


#: Message ids per aggregate query of `_blocks`: 2^17 keep a block's payloads near 5 MB for two 1 kHz topics
#: (2^20 took the peak memory of a 10-minute bag's fit from 2.4-3.1x the recording's arrays to 3.8-4.8x)
_ID_BLOCK = 1 << 17


def _ints(text: str | None, n: int) -> np.ndarray | None:
    """The n comma-separated integers SQLite's group_concat made, or None when they are not n integers."""
    import warnings

    if n == 0:
        return np.zeros(0, np.int64)
    if text is None:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy warns, and stops, at what is not an integer
        try:
            out = np.fromstring(text, dtype=np.int64, sep=",")
        except (DeprecationWarning, ValueError):
            return None
    return out if out.size == n else None


def _blocks(conn: sqlite3.Connection, tid: int, lo: int | None, hi: int | None, source: str):
    """(log times, payload buffer, payload offsets, payload sizes) of one topic's messages in (timestamp, id)
    order, a block of rows at a time.

    Each block is one aggregate query over a range of ids, in which SQLite concatenates the payloads into one
    blob, so no Python object is made per message (fetching the rows one by one took three quarters of the
    read). The topic's stamps are read first (text, no payloads): when they rise with the ids, as rosbag2
    writes them, the blocks are decoded as they come, one payload block held at a time; otherwise the topic
    is decoded as one batch in (timestamp, id) order.
    """
    where, args = "topic_id = ?", [tid]
    if lo is not None:
        where, args = where + " AND timestamp >= ?", args + [lo]
    if hi is not None:
        where, args = where + " AND timestamp < ?", args + [hi]
    first, last = conn.execute("SELECT min(id), max(id) FROM messages").fetchone()
    if first is None:
        return
    if str(conn.execute("PRAGMA encoding").fetchone()[0]).upper() != "UTF-8":
        yield from _row_blocks(conn, where, args, source)  # group_concat would convert a UTF-16 file's blobs
        return
    damaged = RecordingError(f"{source}: a message row is damaged (its timestamp or payload is not what rosbag2 "
                             "writes)")
    ranges = [(s0, s0 + _ID_BLOCK) for s0 in range(int(first), int(last) + 1, _ID_BLOCK)]
    # a damaged row (NULL, or a number or text where rosbag2 writes an integer stamp and a blob) shows as a
    # count that does not match, or text that is not integers (a typeof() per row cost a third of the read)
    keys = []
    for r in ranges:  # a range of rowids is scanned in rowid order, so ties in time keep the id order
        n, stamps = conn.execute(f"SELECT count(*), group_concat(timestamp) FROM messages WHERE {where} AND id >= ? "
                                 "AND id < ?", args + list(r)).fetchone()
        log_t = _ints(stamps, n)
        if log_t is None:
            raise damaged
        keys.append(log_t)
    log_t = np.concatenate(keys)
    in_order = bool(np.all(np.diff(log_t) >= 0))
    payloads = []
    for r, t_r in zip(ranges, keys):
        if not t_r.size:
            continue
        query = f"FROM messages WHERE {where} AND id >= ? AND id < ?"
        n, short, long, blob = conn.execute(f"SELECT count(*), min(length(data)), max(length(data)), "
                                            f"CAST(group_concat(data, '') AS BLOB) {query}", args + list(r)).fetchone()
        if n != t_r.size or short is None or blob is None:
            raise damaged
        if short == long:  # one message size (a stamped topic with one frame_id): no sizes to fetch
            size = np.full(n, short, np.int64)
        else:
            size = _ints(conn.execute(f"SELECT group_concat(length(data)) {query}", args + list(r)).fetchone()[0], n)
        if size is None or len(blob) != int(size.sum()):
            raise damaged
        data = np.zeros(n, np.int64)
        np.cumsum(size[:-1], out=data[1:])
        if in_order:
            yield t_r, np.frombuffer(blob, np.uint8), data, size
        else:
            payloads.append((np.frombuffer(blob, np.uint8), data, size))
    if payloads:  # (timestamp, id) order: the ids too
        parts = [_ints(conn.execute(f"SELECT group_concat(id) FROM messages WHERE {where} AND id >= ? AND id < ?",
                                    args + list(r)).fetchone()[0], t_r.size) for r, t_r in zip(ranges, keys)]
        if any(part is None for part in parts):
            raise damaged
        ids = np.concatenate(parts)
        order = np.lexsort((ids, log_t))
        starts = np.cumsum([0] + [p[0].size for p in payloads[:-1]])
        data = np.concatenate([p[1] + s0 for p, s0 in zip(payloads, starts)])
        size = np.concatenate([p[2] for p in payloads])
        yield log_t[order], np.concatenate([p[0] for p in payloads]), data[order], size[order]


def _row_blocks(conn: sqlite3.Connection, where: str, args: list, source: str):
    """`_blocks` one row at a time (a database whose text encoding is not UTF-8)."""
    cur = conn.execute(f"SELECT timestamp, data FROM messages WHERE {where} ORDER BY timestamp, id", args)
    while rows := cur.fetchmany(_BLOCK):
        stamps, blobs = zip(*rows)
        n = len(blobs)
        try:  # a damaged row holds NULL or a number where rosbag2 wrote an integer stamp and a blob
            log_t = np.fromiter(stamps, np.int64, n)
            buf = np.frombuffer(b"".join(blobs), np.uint8)
        except (TypeError, ValueError, OverflowError):
            raise RecordingError(f"{source}: a message row is damaged (its timestamp or payload is not what "
                                 "rosbag2 writes)") from None
        size = np.fromiter(map(len, blobs), np.int64, n)
        data = np.zeros(n, np.int64)
        np.cumsum(size[:-1], out=data[1:])
        yield log_t, buf, data, size

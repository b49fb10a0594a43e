"""ROS 2 message definitions and vectorised CDR for the fixed-layout messages springlike logs.

CDR (little-endian, XCDR1 as ROS 2 writes it): a 4-byte encapsulation header
(00 01 00 00), then fields aligned to their size relative to the byte after the
header. A ``std_msgs/Header`` is ``int32 sec, uint32 nanosec, string frame_id``
(u32 length including the NUL, then the bytes); the float64 fields that follow
start at the next multiple of 8. With that rule the position of every field of
WrenchStamped, PoseStamped and PointStamped follows from the frame_id length,
so whole chunks decode by numpy gathers. Anything else (big-endian payloads,
short messages) is left to mcap-ros2-support's decoder.
"""

from __future__ import annotations

import numpy as np

from .mcap_scan import gather

__all__ = ["MSGDEFS", "decode_stamped", "encode_stamped", "encode_string", "encode_joint_state",
           "decode_joint_state_fixed", "FORCE_TYPE", "POSE_TYPES", "JOINT_TYPE", "STRING_TYPE"]

FORCE_TYPE = "geometry_msgs/msg/WrenchStamped"
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PointStamped")
JOINT_TYPE = "sensor_msgs/msg/JointState"
STRING_TYPE = "std_msgs/msg/String"

_SEP = "=" * 80 + "\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_VEC3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
_POINT = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
_QUAT = "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"

#: ros2msg definitions (the concatenated form rosbag2 and mcap write).
MSGDEFS = {
    FORCE_TYPE: "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n" + _SEP + _HEADER + _SEP + _TIME + _SEP
    + "MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n" + _SEP + _VEC3,
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose\n" + _SEP + _HEADER + _SEP
    + _TIME + _SEP + "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
    + _SEP + _POINT + _SEP + _QUAT,
    "geometry_msgs/msg/PointStamped": "std_msgs/Header header\ngeometry_msgs/Point point\n" + _SEP + _HEADER + _SEP
    + _TIME + _SEP + _POINT,
    JOINT_TYPE: "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
    + _SEP + _HEADER + _SEP + _TIME,
    STRING_TYPE: "string data\n",
}


def _align(x: np.ndarray | int, a: int):
    return (x + (a - 1)) // a * a


def decode_stamped(buf: np.ndarray, data: np.ndarray, size: np.ndarray, n_float: int):
    """Header stamps (ns) and the first `n_float` float64 after the header, for every message.

    Returns (stamp_ns, values (n, n_float), ok mask). Messages with ok False were
    not little-endian CDR of the expected size and need the generic decoder.
    """
    n = data.shape[0]
    ok = (size >= 16) & (buf[np.minimum(data + 1, buf.shape[0] - 1)] == 1) & (buf[data] == 0)
    body = data + 4
    safe = np.where(ok, body, 0)
    flen = gather(buf, safe + 8, "<u4").astype(np.int64)
    rel = _align(12 + flen, 8)
    ok &= size >= 4 + rel + 8 * n_float
    pos = np.where(ok, body + rel, 0)
    sec = gather(buf, safe, "<i4").astype(np.int64)
    nsec = gather(buf, safe + 4, "<u4").astype(np.int64)
    values = gather(buf, pos, "<f8", n_float) if n else np.zeros((0, n_float))
    return sec * 1_000_000_000 + nsec, values.reshape(n, n_float), ok


def _header_bytes(frame_id: str) -> tuple[bytes, int]:
    fid = frame_id.encode() + b"\x00"
    head = np.uint32(len(fid)).tobytes() + fid
    return head, 12 + len(fid)


def encode_stamped(stamp_ns: np.ndarray, values: np.ndarray, frame_id: str = "") -> tuple[bytes, int]:
    """CDR payloads of Header + float64 fields, all messages in one buffer; returns (bytes, size per message)."""
    n, k = values.shape
    head, end = _header_bytes(frame_id)
    rel = int(_align(end, 8))
    size = 4 + rel + 8 * k
    out = np.zeros((n, size), dtype=np.uint8)
    out[:, 1] = 1  # CDR_LE encapsulation
    sec = (stamp_ns // 1_000_000_000).astype("<i4")
    nsec = (stamp_ns % 1_000_000_000).astype("<u4")
    out[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
    out[:, 12 : 12 + len(head)] = np.frombuffer(head, dtype=np.uint8)
    out[:, 4 + rel :] = np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(n, 8 * k)
    return out.tobytes(), size


def encode_string(text: str) -> bytes:
    data = text.encode() + b"\x00"
    return b"\x00\x01\x00\x00" + np.uint32(len(data)).tobytes() + data


def encode_joint_state(stamp_ns: int, positions: np.ndarray, names: list[str], frame_id: str = "") -> bytes:
    """One JointState payload (position only; empty velocity and effort)."""
    head, _ = _header_bytes(frame_id)
    out = bytearray(np.int32(stamp_ns // 1_000_000_000).tobytes() + np.uint32(stamp_ns % 1_000_000_000).tobytes() + head)
    out += b"\x00" * (_align(len(out), 4) - len(out))
    out += np.uint32(len(names)).tobytes()
    for name in names:
        out += b"\x00" * (_align(len(out), 4) - len(out))
        b = name.encode() + b"\x00"
        out += np.uint32(len(b)).tobytes() + b
    out += b"\x00" * (_align(len(out), 4) - len(out))
    out += np.uint32(len(positions)).tobytes()
    out += b"\x00" * (_align(len(out), 8) - len(out))
    out += np.asarray(positions, dtype="<f8").tobytes()
    for _ in range(2):  # velocity, effort: empty sequences
        out += b"\x00" * (_align(len(out), 4) - len(out))
        out += np.uint32(0).tobytes()
    return b"\x00\x01\x00\x00" + bytes(out)


def decode_joint_state_fixed(buf: np.ndarray, data: np.ndarray, size: np.ndarray):
    """JointState positions when every message has the first one's names and size; else None.

    Returns (stamp_ns, positions (n, k)) or None.
    """
    if data.size == 0:
        return None
    d0, s0 = int(data[0]), int(size[0])
    if np.any(size != s0) or buf[d0] != 0 or buf[d0 + 1] != 1:
        return None
    first = buf[d0 + 4 : d0 + s0].tobytes()
    (flen,) = np.frombuffer(first, "<u4", 1, 8)
    pos = _align(12 + int(flen), 4)
    if pos + 4 > len(first):
        return None
    (count,) = np.frombuffer(first, "<u4", 1, pos)
    pos += 4
    for _ in range(int(count)):
        pos = _align(pos, 4)
        if pos + 4 > len(first):
            return None
        (slen,) = np.frombuffer(first, "<u4", 1, pos)
        pos += 4 + int(slen)
    names_end = pos
    pos = _align(pos, 4)
    if pos + 4 > len(first):
        return None
    (k,) = np.frombuffer(first, "<u4", 1, pos)
    vals = _align(pos + 4, 8)
    if vals + 8 * int(k) > len(first):
        return None
    # the frame_id and names must be the same bytes in every message for the layout to be fixed
    region = gather(buf, data + 4 + 8, "u1", names_end - 8)
    if np.any(region != region[0]):
        return None
    stamps, _, ok = decode_stamped(buf, data, size, 0)
    if not ok.all():
        return None
    positions = gather(buf, data + 4 + vals, "<f8", int(k)).reshape(-1, int(k))
    return stamps, positions

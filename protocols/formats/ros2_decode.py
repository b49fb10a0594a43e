"""Decoding batches of ROS 2 messages into growing per-channel buffers: what the MCAP reader and the rosbag2
sqlite3 reader share.

Both hand over a batch of one channel's messages as byte offsets and sizes into one buffer (an MCAP chunk, a
block of sqlite3 rows joined), with their log times. WrenchStamped, PoseStamped and PointStamped decode by
numpy gathers (`ros2_cdr.decode_stamped`), a fixed-layout JointState likewise; what does not fit the fixed
layout, TF messages and JointStates of varying layout go through a generic decoder the caller supplies.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import RecordingError
from .ros2_cdr import decode_joint_state_fixed, decode_stamped
from .streams import GrowingArray, Streams
from .tf import TransformBuffer

__all__ = ["ChannelBuffers", "decode_batch", "streams_of", "cdr_frame_id"]


def cdr_frame_id(buf: np.ndarray, data: int, size: int) -> str:
    """header.frame_id of one little-endian CDR stamped message ('' when it cannot be read)."""
    if size < 16:
        return ""
    n = int(np.frombuffer(buf[data + 12 : data + 16].tobytes(), "<u4")[0])
    if n < 1 or 16 + n > size:
        return ""
    return buf[data + 16 : data + 15 + n].tobytes().decode(errors="replace")


class ChannelBuffers:
    """Per-channel decoded values, appended chunk by chunk into buffers that grow in place.

    Only what the Recording needs is kept: one time base (header stamps or log
    times), x and y (z too for a force that TF will rotate), and the running
    range of the handle's z for the planarity check.
    """

    def __init__(self, source: str, *, pick: int = 0, counts: dict[int, int] | None = None) -> None:
        self.times: dict[int, GrowingArray] = {}
        self.values: dict[int, list[GrowingArray]] = {}  # per channel, one buffer per part that `add` is given
        self.frames: dict[int, str] = {}  # each stamped channel's header.frame_id (its first message's)
        self.transforms = TransformBuffer(source)
        self.pick, self.counts = pick, counts or {}

    def add(self, cid: int, stamps: np.ndarray, log_t: np.ndarray, *parts: np.ndarray) -> None:
        """Append one chunk's messages of channel `cid`: the chosen time base and each part's values."""
        if cid not in self.times:
            hint = self.counts.get(cid, 0)
            self.times[cid] = GrowingArray(np.int64, 0, hint)
            self.values[cid] = [GrowingArray(np.float64, 0, hint) for _ in parts]
        self.times[cid].append(stamps if self.pick == 0 else log_t)
        for buf, part in zip(self.values[cid], parts):
            buf.append(part)

    def add_pose(self, cid: int, stamps: np.ndarray, log_t: np.ndarray, values: np.ndarray) -> None:
        """x, y and z kept as three columns (interpolated one at a time; z is dropped when it does not move)."""
        self.add(cid, stamps, log_t, values[:, 0], values[:, 1], values[:, 2])

    def get(self, ids: list[int], *empty: tuple[int, ...]) -> tuple[np.ndarray, list[np.ndarray]]:
        """(times ns, [values of each part]) of the channels `ids`, in their order; the buffers are handed
        over, not copied, when there is one channel. `empty`: each part's shape when no message came."""
        ids = [cid for cid in ids if cid in self.times]
        if not ids:
            return np.zeros(0, np.int64), [np.zeros(shape) for shape in empty]
        times = [self.times.pop(cid).take() for cid in ids]
        parts = [[buf.take() for buf in self.values.pop(cid)] for cid in ids]
        if len(ids) == 1:
            return times[0], parts[0]
        return np.concatenate(times), [np.concatenate([p[k] for p in parts]) for k in range(len(empty))]

def streams_of(buffers: ChannelBuffers, roles: dict[str, list[int]], strings: dict[int, list], *, source: str,
               meta: dict[str, Any], t0: int | None, time_source: str, force_width: int,
               pose_frame: tuple[str, str] | None) -> Streams:
    """The `Streams` of a decoded log: the force, the pose (unless TF gives it), joints and phase markers of
    the channels `roles` names, the buffers handed over."""
    f_t, (force,) = buffers.get(roles["force"], (0, force_width))
    out = Streams(source=source, force_t=f_t, force=force, meta=meta, t0=t0, time_source=time_source,
                  markers=[m for cid in roles["phase"] for m in strings.get(cid, [])])
    if roles["pose"] and pose_frame is None:
        out.pose_t, out.pose = buffers.get(roles["pose"], (0,), (0,), (0,))
    if roles["joint"]:
        j_t, (q,) = buffers.get(roles["joint"], (0, 0))
        if q.size:
            out.joints = (j_t, q)
    if pose_frame is not None:
        out.transforms = buffers.transforms
        out.force_frame = buffers.frames.get(roles["force"][0], "") if roles["force"] else ""
    return out


def decode_batch(streams: ChannelBuffers, strings: dict[int, list], cid: int, role: str, buf: np.ndarray,
                 data: np.ndarray, size: np.ndarray, log_t: np.ndarray, decoder: Callable[[], Callable[[bytes], Any]],
                 *, source: str, force_width: int = 3, static: bool = False) -> None:
    """Decode one batch of channel `cid`'s messages (payloads at `data`, `size` in `buf`) in its `role`
    (force, pose, joint, phase or tf) into `streams` (phase markers into `strings`). `decoder()` gives the
    generic bytes -> message decoder of the channel's type, asked for only when a message needs it."""
    if role == "tf":
        dec = decoder()
        for d, sz in zip(data, size):
            streams.transforms.add_message(dec(buf[d : d + sz].tobytes()), static)
        return
    if role in ("force", "pose"):
        if cid not in streams.frames:
            streams.frames[cid] = cdr_frame_id(buf, int(data[0]), int(size[0]))
        stamps, values, ok = decode_stamped(buf, data, size, 3)
        if not ok.all():
            dec = decoder()
            for i in np.flatnonzero(~ok):
                msg = dec(buf[data[i] : data[i] + size[i]].tobytes())
                stamps[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                vec = msg.wrench.force if role == "force" else (msg.pose.position if hasattr(msg, "pose") else msg.point)
                values[i] = (vec.x, vec.y, vec.z)
        if role == "force":
            streams.add(cid, stamps, log_t, values[:, :force_width])
        else:
            streams.add_pose(cid, stamps, log_t, values)
    elif role == "joint":
        fixed = decode_joint_state_fixed(buf, data, size)
        if fixed is None:
            dec = decoder()
            msgs = [dec(buf[d : d + s].tobytes()) for d, s in zip(data, size)]
            stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs], np.int64)
            k = {len(m.position) for m in msgs}
            if len(k) != 1:
                raise RecordingError(f"{source}: JointState messages carry different numbers of joints {sorted(k)}")
            fixed = (stamps, np.array([list(m.position) for m in msgs], dtype=float))
        streams.add(cid, fixed[0], log_t, fixed[1])  # (messages, joints)
    else:  # phase markers: few messages
        for d, s, lt in zip(data, size, log_t):
            raw = buf[d : d + s].tobytes()
            n = int(np.frombuffer(raw, "<u4", 1, 4)[0]) if len(raw) >= 8 else 0
            strings.setdefault(cid, []).append((int(lt), raw[8 : 8 + max(n - 1, 0)].decode(errors="replace")))

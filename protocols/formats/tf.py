"""TF frames: the handle position as a frame's origin, and the wrench rotated into the pose frame.

Robots such as UR and Franka publish the end-effector pose only on ``/tf``
(tf2_msgs/msg/TFMessage) and the wrench in the force sensor's frame. A
TransformStamped with ``header.frame_id`` P and ``child_frame_id`` C gives C's
pose in P: a point p_C in C is ``p_P = R p_C + t``. A chain of transforms
P -> A -> ... -> C (edges may be walked backwards, through their inverse) is
composed at each requested instant; each dynamic edge is interpolated to it,
translation linearly and rotation by slerp (scipy's `Slerp`), and held at its
first or last value outside its own time span. ``/tf_static`` edges are
constant.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..errors import RecordingError

__all__ = ["TransformBuffer", "TF_TYPE", "parse_pose_frame"]

TF_TYPE = "tf2_msgs/msg/TFMessage"


def parse_pose_frame(spec: str | tuple[str, str] | None) -> tuple[str, str] | None:
    """``"base_link:tool0"`` -> ("base_link", "tool0"); a leading ``/`` on a frame name is dropped."""
    if spec is None:
        return None
    if isinstance(spec, tuple):
        parent, child = spec
    else:
        parent, sep, child = str(spec).partition(":")
        if not sep:
            parent = ""
    parent, child = parent.strip().lstrip("/"), child.strip().lstrip("/")
    if not parent or not child or parent == child:
        raise RecordingError(f"--pose-frame: expected PARENT:CHILD with two different frames "
                             f"(e.g. base_link:tool0), but got {spec!r}")
    return parent, child


class TransformBuffer:
    """The transforms of a log, by edge (parent, child); rows are added message by message or in arrays."""

    def __init__(self, source: str) -> None:
        self.source = source
        self._rows: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
        self._static: set[tuple[str, str]] = set()

    def add(self, parent: str, child: str, stamp_ns, translation, quaternion_xyzw, static: bool = False) -> None:
        """One or more transforms of the edge parent -> child (stamps ns; quaternions x, y, z, w)."""
        key = (parent.lstrip("/"), child.lstrip("/"))
        stamp = np.atleast_1d(np.asarray(stamp_ns, np.int64))
        self._rows.setdefault(key, []).append((stamp, np.asarray(translation, float).reshape(-1, 3),
                                               np.asarray(quaternion_xyzw, float).reshape(-1, 4)))
        if static:
            self._static.add(key)

    def add_message(self, msg, static: bool = False) -> None:
        """Every TransformStamped of a decoded tf2_msgs/msg/TFMessage (mcap-ros2-support or rosbags)."""
        for tr in msg.transforms:
            st, tt, q = tr.header.stamp, tr.transform.translation, tr.transform.rotation
            self.add(tr.header.frame_id, tr.child_frame_id, st.sec * 1_000_000_000 + st.nanosec,
                     (tt.x, tt.y, tt.z), (q.x, q.y, q.z, q.w), static=static)

    def extend(self, other: "TransformBuffer") -> None:
        for key, rows in other._rows.items():
            self._rows.setdefault(key, []).extend(rows)
        self._static |= other._static

    def __bool__(self) -> bool:
        return bool(self._rows)

    def edges_text(self) -> str:
        return ", ".join(f"{p} -> {c}" + (" (static)" if (p, c) in self._static else "")
                         for p, c in sorted(self._rows)) or "none"

    def _path(self, parent: str, child: str) -> list[tuple[tuple[str, str], bool]]:
        """The edges from parent to child, each with True when walked forwards."""
        links: dict[str, list[tuple[str, tuple[str, str], bool]]] = {}
        for p, c in self._rows:
            links.setdefault(p, []).append((c, (p, c), True))
            links.setdefault(c, []).append((p, (p, c), False))
        prev: dict[str, tuple[str, tuple[str, str], bool] | None] = {parent: None}
        queue = deque([parent])
        while queue:
            node = queue.popleft()
            for nxt, key, fwd in links.get(node, []):
                if nxt not in prev:
                    prev[nxt] = (node, key, fwd)
                    queue.append(nxt)
        if child not in prev:
            raise RecordingError(f"{self.source}: no transform from {parent!r} to {child!r} in /tf or /tf_static; "
                                 f"the file has: {self.edges_text()}")
        path = []
        node = child
        while prev[node] is not None:
            node_prev, key, fwd = prev[node]
            path.append((key, fwd))
            node = node_prev
        return path[::-1]

    def _edge_at(self, key: tuple[str, str], t_ns: np.ndarray) -> tuple[Rotation, np.ndarray]:
        rows = self._rows[key]
        stamp = np.concatenate([r[0] for r in rows])
        trans = np.concatenate([r[1] for r in rows])
        quat = np.concatenate([r[2] for r in rows])
        norms = np.linalg.norm(quat, axis=1)
        if np.any(~np.isfinite(norms)) or np.any(norms < 1e-9) or not np.isfinite(trans).all():
            raise RecordingError(f"{self.source}: the transform {key[0]} -> {key[1]} has a non-finite value or a zero quaternion")
        order = np.argsort(stamp, kind="stable")
        stamp, trans, quat = stamp[order], trans[order], quat[order]
        keep = np.concatenate([[True], np.diff(stamp) > 0])
        stamp, trans, quat = stamp[keep], trans[keep], quat[keep]
        n = t_ns.shape[0]
        if key in self._static or stamp.size == 1:
            return Rotation.from_quat(np.repeat(quat[-1:], n, axis=0)), np.repeat(trans[-1:], n, axis=0)
        rel = (stamp - stamp[0]).astype(float)
        at = np.clip((t_ns - stamp[0]).astype(float), rel[0], rel[-1])
        rot = Slerp(rel, Rotation.from_quat(quat))(at)
        return rot, np.column_stack([np.interp(at, rel, trans[:, k]) for k in range(3)])

    def _compose(self, parent: str, child: str, t_ns: np.ndarray) -> tuple[Rotation, np.ndarray]:
        n = t_ns.shape[0]
        rot, trans = Rotation.identity(n), np.zeros((n, 3))
        for key, fwd in self._path(parent, child):
            r, p = self._edge_at(key, t_ns)
            if not fwd:
                r = r.inv()
                p = -r.apply(p)
            trans = trans + rot.apply(p)
            rot = rot * r
        return rot, trans

    def origin(self, parent: str, child: str, t_ns: np.ndarray) -> np.ndarray:
        """Child's origin in parent at each stamp, (n, 3), m."""
        return self._compose(parent, child, np.asarray(t_ns, np.int64))[1]

    def rotation(self, parent: str, frame: str, t_ns: np.ndarray) -> np.ndarray:
        """The rotation matrices (n, 3, 3) taking vectors in `frame` into `parent`."""
        return self._compose(parent, frame.lstrip("/"), np.asarray(t_ns, np.int64))[0].as_matrix()

"""Build small ROS 2 MCAP files message by message, for tests of the reader's edge cases."""

import numpy as np
from mcap.writer import CompressionType, Writer

from protocols.formats.ros2_cdr import MSGDEFS, encode_stamped, encode_string

BASE_NS = 1_650_000_000 * 1_000_000_000


def write_ros2(path, streams, *, chunk_size=1 << 16, compression=CompressionType.ZSTD, **writer_options):
    """streams: list of (topic, type, stamps_ns, values (n, k) or list[str] for String, log_ns or None)."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=compression, **writer_options)
        w.start(profile="ros2", library="test")
        events = []
        for topic, type_name, stamps, values, log in streams:
            sid = w.register_schema(type_name, "ros2msg", MSGDEFS[type_name].encode())
            cid = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
            log = stamps if log is None else log
            if type_name == "std_msgs/msg/String":
                payloads = [encode_string(v) for v in values]
            else:
                blob, size = encode_stamped(np.asarray(stamps, np.int64), np.asarray(values, float), "frame")
                payloads = [blob[i * size : (i + 1) * size] for i in range(len(stamps))]
            events += [(int(lt), cid, p) for lt, p in zip(log, payloads)]
        for lt, cid, p in sorted(events, key=lambda e: e[0]):
            w.add_message(cid, log_time=lt, data=p, publish_time=lt)
        w.finish()
    return path


def wrench(n, rate=1000.0, offset_ns=0):
    stamps = BASE_NS + offset_ns + (np.arange(n) * (1e9 / rate)).astype(np.int64)
    values = np.zeros((n, 6))
    values[:, 0] = np.sin(np.arange(n) / 50.0)
    values[:, 1] = np.cos(np.arange(n) / 70.0)
    return stamps, values


def pose(n, rate=1000.0, offset_ns=0, z=None):
    stamps = BASE_NS + offset_ns + (np.arange(n) * (1e9 / rate)).astype(np.int64)
    values = np.zeros((n, 7))
    values[:, 0] = 1e-3 * np.arange(n) / n
    values[:, 1] = 0.4
    values[:, 2] = 0.0 if z is None else z
    values[:, 6] = 1.0
    return stamps, values

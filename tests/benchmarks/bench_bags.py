"""Bag ingest: springlike's readers against rosbags' own AnyReader + deserialize loop, and split against single MCAP.

1. A rosbag2 bag with sqlite3 storage, WrenchStamped + PoseStamped at 1 kHz (default 10 minutes, 1.2 M
   messages), written by rosbags' Writer. Timed: ``protocols.read_recording(bag)`` (the whole Recording)
   against ``AnyReader([bag])`` iterating ``messages()`` and ``deserialize``-ing each, touching its force
   or position. Prints messages per second and the ratio.
2. The same 10 minutes as one MCAP file and as a split rosbag2 folder of 3 MCAP files with metadata.yaml
   (what ``ros2 bag record --max-bag-size`` leaves). Prints both read times and their ratio (target: 1).

    python tests/benchmarks/bench_bags.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def _payloads(stamps: np.ndarray, values: np.ndarray) -> list[bytes]:
    from protocols.formats.ros2_cdr import encode_stamped

    blob, size = encode_stamped(stamps, values, "base_link")
    return [blob[i * size : (i + 1) * size] for i in range(stamps.size)]


def make_sqlite3(folder: Path, n: int, rng) -> int:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    stamps = 1_700_000_000 * 10**9 + np.arange(n, dtype=np.int64) * 1_000_000
    wrench = np.zeros((n, 6))
    wrench[:, :2] = rng.standard_normal((n, 2))
    pose = np.zeros((n, 7))
    pose[:, :2] = 0.4 + 1e-3 * rng.standard_normal((n, 2))
    pose[:, 6] = 1.0
    with Writer(folder, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        cf = w.add_connection("/ft", "geometry_msgs/msg/WrenchStamped", typestore=ts)
        cp = w.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
        for s, pf, pp in zip(stamps.tolist(), _payloads(stamps, wrench), _payloads(stamps, pose)):
            w.write(cf, s, pf)
            w.write(cp, s, pp)
    return 2 * n


def make_split(single: Path, folder: Path, n: int, rng, parts: int = 3) -> None:
    from ruamel.yaml import YAML

    from protocols import Recording, write_mcap

    t = np.arange(n) / 1000.0
    rec = Recording(t=t, position=0.4 + 1e-3 * rng.standard_normal((n, 2)), force=rng.standard_normal((n, 2)))
    write_mcap(rec, single)
    folder.mkdir()
    names = []
    for k, idx in enumerate(np.array_split(np.arange(n), parts)):
        part = Recording(t=t[idx], position=rec.position[idx], force=rec.force[idx])
        names.append(f"split_{k}.mcap")
        write_mcap(part, folder / names[-1])
    info = {"version": 9, "storage_identifier": "mcap", "relative_file_paths": names,
            "files": [{"path": p} for p in names], "message_count": 2 * n}
    with open(folder / "metadata.yaml", "w") as f:
        YAML(typ="safe").dump({"rosbag2_bagfile_information": info}, f)


def best_of(fn, k=3) -> float:
    best = float("inf")
    for _ in range(k):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    args = ap.parse_args()
    from rosbags.highlevel import AnyReader

    from protocols import read_recording

    n = int(args.minutes * 60 * 1000)
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "sq"
        t0 = time.perf_counter()
        n_msgs = make_sqlite3(bag, n, rng)
        print(f"sqlite3 bag: {n_msgs} messages, {sum(p.stat().st_size for p in bag.iterdir()) / 2**20:.1f} MiB, "
              f"written in {time.perf_counter() - t0:.1f} s")
        ours = best_of(lambda: read_recording(bag))

        def baseline():
            total = 0.0
            with AnyReader([bag]) as reader:
                for conn, _, raw in reader.messages(connections=reader.connections):
                    msg = reader.deserialize(raw, conn.msgtype)
                    total += msg.wrench.force.x if conn.topic == "/ft" else msg.pose.position.x
            return total

        theirs = best_of(baseline, 1)
        print(f"  springlike read_recording: {ours:.2f} s ({n_msgs / ours / 1e6:.2f} M msg/s)")
        print(f"  rosbags AnyReader + deserialize: {theirs:.2f} s ({n_msgs / theirs / 1e6:.2f} M msg/s)")
        print(f"  ratio: {theirs / ours:.1f}x")

        single, split = Path(tmp) / "one.mcap", Path(tmp) / "split"
        make_split(single, split, n, rng)
        t_single = best_of(lambda: read_recording(single))
        t_split = best_of(lambda: read_recording(split))
        print(f"MCAP, {args.minutes:g} min: single file {t_single:.2f} s, split into 3 files {t_split:.2f} s, "
              f"ratio split/single {t_split / t_single:.2f}")


if __name__ == "__main__":
    main()

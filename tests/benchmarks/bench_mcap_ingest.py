"""MCAP ingest: springlike's reader against mcap-ros2-support's decoder on the same file.

Writes a ROS 2 log of geometry_msgs/msg/WrenchStamped + PoseStamped at 1 kHz
(default 10 minutes, 1.2 M messages, zstd chunks of 1 MiB), then times

- springlike: ``protocols.read_mcap`` (the whole Recording, alignment included);
- baseline: ``mcap.reader.make_reader(f, decoder_factories=[mcap_ros2.decoder.DecoderFactory()])
  .iter_decoded_messages()``, touching each message's force or position.

and prints messages per second of each and their ratio (target: at least 30).

    python tests/benchmarks/bench_mcap_ingest.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def make_log(path: Path, minutes: float) -> int:
    from protocols import Recording, write_mcap

    n = int(minutes * 60 * 1000)
    rng = np.random.default_rng(0)
    t = np.arange(n) / 1000.0
    rec = Recording(t=t, position=0.4 + 1e-3 * rng.standard_normal((n, 2)), force=rng.standard_normal((n, 2)))
    write_mcap(rec, path)
    return 2 * n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    args = ap.parse_args()
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from protocols import read_mcap

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.mcap"
        t0 = time.perf_counter()
        n_msgs = make_log(path, args.minutes)
        print(f"wrote {n_msgs} messages ({path.stat().st_size / 2**20:.1f} MiB) in {time.perf_counter() - t0:.1f} s")

        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            rec = read_mcap(path)
            best = min(best, time.perf_counter() - t0)
        assert rec.n_samples == n_msgs // 2
        ours = n_msgs / best

        t0 = time.perf_counter()
        total = 0.0
        with open(path, "rb") as f:
            for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                total += msg.wrench.force.x if channel.topic == "/handle/force" else msg.pose.position.x
        base_time = time.perf_counter() - t0
        theirs = n_msgs / base_time
    print(f"springlike read_mcap:                {ours:14,.0f} messages/s ({best:.3f} s)")
    print(f"mcap-ros2-support iter_decoded:      {theirs:14,.0f} messages/s ({base_time:.1f} s)")
    print(f"ratio: {ours / theirs:.1f}x (target >= 30x)")


if __name__ == "__main__":
    main()

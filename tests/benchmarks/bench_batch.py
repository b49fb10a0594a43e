"""Batch scale-out: 40 recordings on 1 and on 2 worker processes, and the speed-up (target >= 1.8).

The recordings are 20 s stochastic-perturbation logs (Parquet) of linear
subjects whose stiffness changes, fitted with the time-varying (Kalman) method,
a realistic per-recording cost. One worker runs in the calling process; two
workers are a process pool and pay its start-up, so the ratio is conservative.

    python tests/benchmarks/bench_batch.py [--n 40]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=40)
    args = ap.parse_args()
    from protocols import stochastic, write_recording
    from reports.batch import run_batch
    from synthetic import LinearSubject, Noise

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sched = stochastic(rms=0.003, bandwidth=8.0, duration=20.0, seed=0)
        paths = []
        for i in range(args.n):
            subject = LinearSubject(K=np.eye(2) * (200 + 5 * i), K_final=np.eye(2) * 500, B=np.eye(2) * 5,
                                    M=np.eye(2), noise=Noise(0.2, 2e-5))
            paths.append(write_recording(subject.simulate(sched, seed=i), tmp / f"r{i:02d}.parquet"))
        times = {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            res = run_batch(paths, tmp / f"out{workers}", method="timevarying", workers=workers, force=True)
            times[workers] = time.perf_counter() - t0
            assert res.n_failed == 0
    print(f"{args.n} recordings, time-varying fits")
    print(f"1 worker:  {times[1]:7.1f} s")
    print(f"2 workers: {times[2]:7.1f} s")
    print(f"speed-up: {times[1] / times[2]:.2f}x (target >= 1.8)")


if __name__ == "__main__":
    main()

"""Calibration of the Kalman K(t)'s bands over seeded repeats (the cases of tests/ident/kalman_cases.py).

Per case: coverage of the 95 % bands (each entry, instants 1 s from the ends), the RMS of the standardised
errors per force row (1 when calibrated), the smoothed Kxx(t) range (median, 90th percentile, fraction of
records under 5 %) and the time per fit against the time-invariant dynamic fit of the same recording.

    python tests/benchmarks/bench_kalman_calibration.py [--reps 100] [--duration 20]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "ident"))


def main() -> None:
    from kalman_cases import CASES, recording, run

    from ident import fit_dynamic

    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=100)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    print(f"{args.reps} records of {args.duration:g} s per case")
    print("case          coverage Kxx  Kxy   Kyx   Kyy | z RMS row x  row y | Kxx range median  p90  <5% | s/fit  x dynamic")
    for case in CASES:
        t0 = time.perf_counter()
        outs = [run(case, seed, args.duration) for seed in range(args.reps)]
        per_fit = (time.perf_counter() - t0) / args.reps
        t1 = time.perf_counter()
        for seed in range(min(args.reps, 10)):
            fit_dynamic(recording(case, seed, args.duration)[0])
        dyn = (time.perf_counter() - t1) / min(args.reps, 10)
        inside = np.concatenate([o.inside for o in outs]).mean(axis=0).ravel()
        z = np.concatenate([o.z for o in outs])
        rms = np.sqrt(np.mean(z**2, axis=(0, 2)))
        rng = np.array([o.kxx_range for o in outs])
        print(f"{case:12s}  " + "  ".join(f"{c:.3f}" for c in inside)
              + f" | {rms[0]:.2f}  {rms[1]:.2f} | {np.median(rng):.3f}  {np.percentile(rng, 90):.3f}  {np.mean(rng < 0.05):.2f}"
              + f" | {per_fit:.2f}  {per_fit / dyn:.1f}x", flush=True)


if __name__ == "__main__":
    main()

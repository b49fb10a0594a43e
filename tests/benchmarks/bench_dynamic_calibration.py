"""Calibration of the dynamic fit's inference over seeded repeats.

Linear subject (K, B, M of tests/ident/test_dynamic.py), Gaussian perturbation 2 mm RMS to 10 Hz, 0.2 N
force noise white or coloured (first-order, 5 and 1 Hz), with and without 20 um encoder noise: coverage of
the 95 % intervals of K, B and M (entries pooled), the mean standardised error (bias in SE) and the SD of
the standardised errors (1 when calibrated).

    python tests/benchmarks/bench_dynamic_calibration.py [--duration 20] [--reps 400] [--instrument auto]
                                                         [--cutoff 30]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

K = np.array([[320.0, -40.0], [-20.0, 210.0]])
B = np.array([[8.0, 1.0], [1.0, 6.0]])
M = np.array([[1.5, -0.3], [-0.3, 1.1]])


def main() -> None:
    from ident import fit_dynamic
    from protocols import stochastic
    from synthetic import LinearSubject, Noise

    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--reps", type=int, default=400)
    ap.add_argument("--instrument", default="auto")
    ap.add_argument("--cutoff", type=float, default=30.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    for bw in (None, 5.0, 1.0):
        for enc in (0.0, 20e-6):
            t0 = time.perf_counter()
            cover = {n: [] for n in "KBM"}
            z = {n: [] for n in "KBM"}
            for s in range(args.reps):
                rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.2, enc, bw)).simulate(
                    stochastic(0.002, 10.0, args.duration, seed=s), seed=s + 7)
                fit = fit_dynamic(rec, instrument=args.instrument, cutoff=args.cutoff)
                ci = fit.conf_int()
                for n, truth in (("K", K), ("B", B), ("M", M)):
                    cover[n].append((ci[n][..., 0] <= truth) & (truth <= ci[n][..., 1]))
                    z[n].append((getattr(fit, n) - truth) / getattr(fit, f"{n}_se"))
            cells = " ".join(f"{n}: cover {np.mean(cover[n]):.3f} bias {np.mean(z[n]):+.2f} SE sd(z) {np.std(z[n]):.2f}"
                             for n in "KBM")
            print(f"noise {'white' if bw is None else f'{bw:g} Hz':>5}, encoder {1e6 * enc:2.0f} um | {cells} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    print(f"({args.reps} records of {args.duration:g} s per row, instrument {args.instrument}, cutoff {args.cutoff:g} Hz)")


if __name__ == "__main__":
    main()

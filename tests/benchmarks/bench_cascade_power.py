"""The cascade design's power claim against Monte Carlo: `predict_cascade` says power P for the reflex curl test;
200 fits of that protocol (the test's own generator, tests/ident/cascade_cases.py; the delay given, as the
design assumes, and estimated) show the detection rate. Prints predicted and observed power.

    python tests/benchmarks/bench_cascade_power.py [--fits 200] [--duration 10]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fits", type=int, default=200)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()
    from ident import fit_cascade
    from ident.design import NoiseModel
    from ident.design_cascade import predict_cascade
    from tests.ident.cascade_cases import BI, KI, M, cascade_recording

    noise = NoiseModel(force_rms=0.2)
    se0 = predict_cascade(KI, noise, B=BI, M=M, duration=args.duration, delay=0.030).curl_se
    curl = 3.24 * se0  # (1.96 + 1.28) SE: power 0.9
    kr = np.array([[40.0, -curl / 2], [curl / 2, 60.0]])
    des = predict_cascade(KI, noise, B=BI, M=M, K_reflex=kr, duration=args.duration, delay=0.030)
    print(f"design: reflex curl SE {des.curl_se:.2f} N/m, curl {curl:.1f} N/m, predicted power {des.power(curl):.3f}")
    for label, delay in (("delay given", 0.030), ("delay estimated", None)):
        t0 = time.perf_counter()
        hits, est = [], []
        for seed in range(args.fits):
            fit = fit_cascade(cascade_recording(seed, duration=args.duration, Kr=kr, Br=np.zeros((2, 2))), delay=delay)
            r = fit.curl_of("reflex")
            hits.append(r["curl_p"] < 0.05)
            est.append(r["curl"])
        rate = float(np.mean(hits))
        print(f"{label}: detected {rate:.3f} (binomial SE {np.sqrt(rate * (1 - rate) / args.fits):.3f}); "
              f"Monte Carlo SD of the curl {np.std(est, ddof=1):.2f} N/m; {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()

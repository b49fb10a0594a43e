"""The cascade design's power claim against Monte Carlo. `predict_cascade` says power P for the reflex curl test;
200 fits of that protocol (the test's own generator, tests/ident/cascade_cases.py, independent of the design's)
show the detection rate. Two claims:

1. the delay given: the design at the delay given, at the curl for which it predicts 0.9; the fits with the delay
   given and (for contrast) estimated;
2. the delay estimated (`estimate_delay`, a simulation-based power on the design's own generator): the curl for
   which that design predicts 0.9 (found by root-finding on its prediction, common random numbers), then fits of
   the test's generator that estimate the delay.

Prints predicted and observed power.

    python tests/benchmarks/bench_cascade_power.py [--fits 200] [--duration 10] [--draws 200]
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # many small least-squares problems: threads only contend

import numpy as np
from scipy import optimize

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def reflex(curl: float) -> np.ndarray:
    """A weak position reflex (40-60 N/m, no velocity gain) with unequal heteronymous gains: curl `curl`."""
    return np.array([[40.0, -curl / 2], [curl / 2, 60.0]])


def observe(curl: float, fits: int, duration: float, delay: float | None, label: str) -> float:
    from ident import fit_cascade
    from tests.ident.cascade_cases import cascade_recording

    t0 = time.perf_counter()
    hits, est = [], []
    for seed in range(fits):
        fit = fit_cascade(cascade_recording(seed, duration=duration, Kr=reflex(curl), Br=np.zeros((2, 2))), delay=delay)
        r = fit.curl_of("reflex")
        hits.append(r["curl_p"] < 0.05)
        est.append(r["curl"])
    rate = float(np.mean(hits))
    print(f"  {label}: detected {rate:.3f} (binomial SE {np.sqrt(rate * (1 - rate) / fits):.3f}); "
          f"Monte Carlo SD of the curl {np.std(est, ddof=1):.2f} N/m; {time.perf_counter() - t0:.0f} s")
    return rate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fits", type=int, default=200)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--draws", type=int, default=200, help="the estimate_delay design's simulated fits")
    args = ap.parse_args()
    from ident.design import NoiseModel
    from ident.timedomain.cascade_design import predict_cascade
    from tests.ident.cascade_cases import BI, KI, M

    noise = NoiseModel(force_rms=0.2)
    common = dict(B=BI, M=M, duration=args.duration, delay=0.030)
    se0 = predict_cascade(KI, noise, **common).curl_se
    curl = 3.24 * se0  # (1.96 + 1.28) SE: power 0.9
    des = predict_cascade(KI, noise, K_reflex=reflex(curl), **common)
    print(f"1. design, delay given: reflex curl SE {des.curl_se:.2f} N/m, curl {curl:.1f} N/m, "
          f"predicted power {des.power(curl):.3f}")
    observe(curl, args.fits, args.duration, 0.030, "fits, delay given")
    observe(curl, args.fits, args.duration, None, "fits, delay estimated")
    t0 = time.perf_counter()

    @functools.lru_cache(maxsize=None)  # brentq and the bracket revisit curls: 200 fits each
    def predicted(c: float) -> tuple[float, float]:
        d = predict_cascade(KI, noise, K_reflex=reflex(c), estimate_delay=True, draws=args.draws, seed=10_000, **common)
        return d.power(c), d.power_se(c)

    p_weak, se_weak = predicted(curl)
    print(f"   design with estimate_delay at this curl: predicted power {p_weak:.3f} +/- {se_weak:.3f}")
    # the rejection rate of the design's simulated fits is a step function of the curl (common random numbers)
    hi = 2 * curl
    while predicted(hi)[0] < 0.9:
        hi *= 2
    curl9 = float(optimize.brentq(lambda c: predicted(c)[0] - 0.9, hi / 2 if hi > 2 * curl else curl, hi, xtol=0.5))
    pred, pred_se = predicted(curl9)
    print(f"2. design, delay estimated ({args.draws} draws): power {pred:.3f} +/- {pred_se:.3f} at curl {curl9:.1f} N/m "
          f"({time.perf_counter() - t0:.0f} s)")
    rate = observe(curl9, args.fits, args.duration, None, "fits, delay estimated")
    print(f"   observed - predicted: {100 * (rate - pred):+.1f} points "
          f"(combined binomial SE {100 * np.sqrt(pred_se**2 + rate * (1 - rate) / args.fits):.1f})")


if __name__ == "__main__":
    main()

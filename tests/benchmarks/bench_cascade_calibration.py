"""Calibration of the cascade's inference over seeded repeats (tests/ident/cascade_cases.py's recordings: a
symmetric intrinsic K, a delayed reflex with curl -80 N/m, 20 s Gaussian perturbation to 15 Hz, 20 um
encoder noise), with the delay estimated: the size of the 5 % intrinsic curl test (the intrinsic K is
spring-like, so it should reject 5 % of the time), the coverage of the 95 % intervals of the intrinsic and
reflex K entries, the z RMS and mean z of every K_i and K_r entry (issue 27: z RMS within 0.9-1.15 under
5 Hz coloured force noise with the delay estimated), the RMS of the delay's error (ms), for white and 5 Hz
coloured force noise.

    python tests/benchmarks/bench_cascade_calibration.py [--reps 400] [--duration 20]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests.ident, when run as a script


def main() -> None:
    from ident import fit_cascade
    from tests.ident.cascade_cases import KI, KR, cascade_recording

    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=400)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    for label, options in (("white 0.2 N", {}), ("5 Hz 0.4 N", {"force_rms": 0.4, "noise_bandwidth": 5.0})):
        t0 = time.perf_counter()
        reject, cover_i, cover_r, delay_err, z = [], [], [], [], []
        for seed in range(args.reps):
            fit = fit_cascade(cascade_recording(seed, duration=args.duration, **options))
            reject.append(fit.curl_of("intrinsic")["curl_p"] < 0.05)
            q = stats.t.ppf(0.975, fit.df)
            for name, truth, out in (("K_i", KI, cover_i), ("K_r", KR, cover_r)):
                out.append(np.abs(fit.matrix(name) - truth) <= q * fit.matrix_se(name))
            z.append(np.r_[((fit.matrix("K_i") - KI) / fit.matrix_se("K_i")).ravel(),
                           ((fit.matrix("K_r") - KR) / fit.matrix_se("K_r")).ravel()])
            delay_err.append(fit.delay - 0.030)
        n = args.reps
        print(f"{label}: intrinsic curl size {np.mean(reject):.3f} (binomial SD {np.sqrt(0.05 * 0.95 / n):.3f}); "
              f"coverage K_i {' '.join(f'{c:.3f}' for c in np.mean(cover_i, axis=0).ravel())}, "
              f"K_r {' '.join(f'{c:.3f}' for c in np.mean(cover_r, axis=0).ravel())}; "
              f"z RMS (K_i, K_r) {' '.join(f'{r:.3f}' for r in np.sqrt(np.mean(np.square(z), axis=0)))}, "
              f"mean z {' '.join(f'{m:+.3f}' for m in np.mean(z, axis=0))}; "
              f"delay RMS error {1e3 * np.sqrt(np.mean(np.square(delay_err))):.2f} ms; {time.perf_counter() - t0:.0f} s",
              flush=True)


if __name__ == "__main__":
    main()

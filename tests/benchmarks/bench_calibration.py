"""Calibration of the static fit's inference over seeded repeats (the suite runs smaller versions).

For every condition of `tests/ident/calibration.py` (isotropic, 10:1 anisotropic, cross-row correlation
0.9, stiffness CV 0.03 and 0.1) and 8, 16 and 40 epochs: the size of the 5 % curl test, the coverage of
the 95 % intervals of the K entries and of the curl, and the empirical SD of the curl over the RMS of
its reported SE, for the robust (default) and the classical covariance.

    python tests/benchmarks/bench_calibration.py [--reps 2000] [--cov robust,classical] [--conditions "cv 0.03,cv 0.1"]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # many small least-squares problems: threads only contend

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests.ident, when run as a script


def main() -> None:
    from tests.ident import calibration as cal

    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--cov", default="robust,classical")
    ap.add_argument("--conditions", default=",".join(cal.CONDITIONS), help="comma-separated names of CONDITIONS")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    print(f"{'cov':<10} {'condition':<18} {'epochs':>6} {'size':>6} {'K cover (xx xy yx yy)':>26} {'curl cover':>10} "
          f"{'SD/SE':>6} {'s':>5}")
    for cov in args.cov.split(","):
        for cond in args.conditions.split(","):
            for n in cal.EPOCHS:
                t0 = time.perf_counter()
                out = cal.run(cond, n, args.reps, cov=cov)
                cover = " ".join(f"{c:.3f}" for c in out.cover.mean(axis=0).ravel())
                print(f"{cov:<10} {cond:<18} {n:6d} {out.size:6.3f} {cover:>26} {out.curl_cover.mean():10.3f} "
                      f"{out.sd_over_se:6.3f} {time.perf_counter() - t0:5.0f}", flush=True)
    print(f"({args.reps} fits per row; binomial SD of a 5 % rate: {np.sqrt(0.05 * 0.95 / args.reps):.4f})")


if __name__ == "__main__":
    main()

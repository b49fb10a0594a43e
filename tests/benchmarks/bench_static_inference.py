"""Cost of the static fit's exact reference (`ident.exact`) against the Bell-McCaffrey t it replaced.

For 8, 16 and 40 epochs (stiffness CV 0.1), times `fit_static` and then the curl test and the four
entries' 95 % intervals: as it is (the exact reference built in the fit and inverted for the test), and
with the reference left out, so that the test is t at the Bell-McCaffrey df, the baseline. Prints the
ratio of the whole (fit + inference).

    python tests/benchmarks/bench_static_inference.py [--fits 100]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # many small least-squares problems: threads only contend

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests.ident, when run as a script


def main() -> None:
    import ident.static.fit as static_module
    from ident import fit_static
    from tests.ident import calibration as cal

    ap = argparse.ArgumentParser()
    ap.add_argument("--fits", type=int, default=100)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    print(f"{'epochs':>6} {'fit ms':>8} {'exact ms':>9} {'fit ms':>8} {'t (BM) ms':>10} {'exact / t (whole)':>18}")
    print(f"{'':>6} {'with the exact reference':>18} {'Bell-McCaffrey t':>20}")
    for n in cal.EPOCHS:
        sched = cal.schedule(n)
        recs = [cal.recording("cv 0.1", n, s, sched=sched) for s in range(args.fits)]
        t0 = time.perf_counter()
        fits = [fit_static(r) for r in recs]  # with the exact reference built
        t1 = time.perf_counter()
        for f in fits:
            f.curl_test()
            f.conf_int()
        t2 = time.perf_counter()
        built = static_module.ExactReference
        static_module.ExactReference = lambda *a, **k: None  # the fit as it was: no reference
        try:
            plain = [fit_static(r) for r in recs]
        finally:
            static_module.ExactReference = built
        t3 = time.perf_counter()
        for f in plain:
            f.curl_test()
            f.conf_int()
        t4 = time.perf_counter()
        per = 1e3 / args.fits
        exact, bm = (t2 - t0), (t4 - t2)
        print(f"{n:6d} {(t1 - t0) * per:8.1f} {(t2 - t1) * per:9.1f} {(t3 - t2) * per:8.1f} {(t4 - t3) * per:10.2f} "
              f"{exact / bm:18.2f}x")


if __name__ == "__main__":
    main()

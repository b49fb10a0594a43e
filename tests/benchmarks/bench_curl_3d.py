"""Size and power of the 3-D static fit's joint curl test (Ka = 0, three contrasts), and the coverage of
K's intervals, over seeded repeats (the suite runs a smaller version: tests/ident/test_curl_3d.py).

For each condition of `tests/ident/calibration_3d.py` and 8, 16 and 40 epochs along the cube's diagonals:
the test's size at 5 % with springlike's reference (the Wald statistic against its distribution simulated
under the fitted working model) and with F(3, n - 3) (the plausible wrong reference), the coverage of the
95 % intervals of the nine entries, and the power at ||Ka||/||Ks|| = 0.02 and 0.05.

    python tests/benchmarks/bench_curl_3d.py [--reps 2000] [--conditions "cv 0.1, anisotropic"] [--epochs 8,16]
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
    from tests.ident import calibration_3d as cal

    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--conditions", default=";".join(cal.CONDITIONS), help="semicolon-separated CONDITIONS")
    ap.add_argument("--epochs", default="8,16,40")
    ap.add_argument("--power-reps", type=int, default=500)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    print(f"{'condition':<22} {'epochs':>6} {'size':>6} {'size F':>7} {'K cover':>8} {'power .02':>9} "
          f"{'power .05':>9} {'s':>6}")
    for cond in args.conditions.split(";"):
        for n in (int(e) for e in args.epochs.split(",")):
            t0 = time.perf_counter()
            null = cal.run(cond, n, args.reps)
            power = [cal.run(cond, n, args.power_reps, seed0=10_000_000, K=cal.with_curl(r)).size()
                     for r in (0.02, 0.05)]
            print(f"{cond:<22} {n:>6} {null.size():>6.3f} {null.size_f():>7.3f} {null.cover.mean():>8.3f} "
                  f"{power[0]:>9.3f} {power[1]:>9.3f} {time.perf_counter() - t0:>6.0f}", flush=True)


if __name__ == "__main__":
    main()

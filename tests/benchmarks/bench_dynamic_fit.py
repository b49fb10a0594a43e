"""Dynamic fit of a 10-minute 1 kHz recording against a bare numpy.linalg.lstsq on the same design.

The recording is a linear subject under a 10 Hz stochastic perturbation. The
baseline solves the same regression, F on (1, d, d', d'') at the full 1 kHz
(600,000 rows), with ``numpy.linalg.lstsq``, the derivatives handed to it for
free. springlike's `fit_dynamic` does everything from the raw log: the
zero-phase filter of position and force, the derivatives, the solve and the
Newey-West covariance. Prints both times (best of 5) and the ratio (target <= 1.5, issue 28).

    python tests/benchmarks/bench_dynamic_fit.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def best(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    args = ap.parse_args()
    from ident import filtered_kinematics, fit_dynamic
    from protocols import stochastic
    from synthetic import LinearSubject, Noise

    sched = stochastic(rms=0.003, bandwidth=10.0, duration=args.minutes * 60, seed=0)
    subject = LinearSubject(K=[[320, -40], [-20, 210]], B=[[8, 1], [1, 6]], M=[[1.5, -0.3], [-0.3, 1.1]],
                            noise=Noise(0.2, 20e-6))
    rec = subject.simulate(sched, seed=1)
    xf, v, a, ff = filtered_kinematics(rec.t, rec.position, rec.force, cutoff=30.0)
    design = np.column_stack([np.ones(rec.n_samples), xf, v, a])
    t_lstsq = best(lambda: np.linalg.lstsq(design, ff, rcond=None))
    t_fit = best(lambda: fit_dynamic(rec, cutoff=30.0))
    fit = fit_dynamic(rec, cutoff=30.0)
    print(f"{rec.n_samples} samples ({args.minutes:g} min at 1 kHz); K = {np.round(fit.K, 1).tolist()} N/m")
    print(f"numpy.linalg.lstsq on the design ({design.shape[0]} x {design.shape[1]}, 2 right-hand sides): {t_lstsq * 1e3:8.1f} ms")
    print(f"springlike fit_dynamic (filter, derivatives, solve, HAC):                  {t_fit * 1e3:8.1f} ms")
    print(f"ratio: {t_fit / t_lstsq:.2f} (target <= 1.5, issue 28)")


if __name__ == "__main__":
    main()

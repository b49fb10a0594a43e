"""The cascade on springlike's own physics: the two-link ArmSubject (muscles, a joint-space reflex
-G_p dq(t - 30 ms) with unequal heteronymous gains, the 30 kN/m robot servo, 0.1 N force and 20 um encoder
noise) under a 2 mm, 15 Hz Gaussian perturbation. The cascade's model is endpoint and linear; its truth here is
the arm's linearisation, K_intrinsic = J^-T R J^-1 and K_reflex = J^-T G_p J^-1. Prints, per fit setting (the
delay given or estimated; the command as instrument or none), the mean and RMS of the standardised errors
(estimate - truth) / SE of the intrinsic and reflex K entries over the records, and the delay's mean and SD.
The simulation costs about as long as the record (about 25 s for 20 s).

    python tests/benchmarks/bench_cascade_arm.py [--records 14] [--duration 20]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # many small least-squares problems: threads only contend

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--records", type=int, default=14)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    from ident import fit_cascade
    from protocols import stochastic
    from synthetic import ArmSubject, Reflex

    arm = ArmSubject(reflex=Reflex(position_gain=[[4.0, 6.0], [1.0, 4.0]], velocity_gain=[[0, 0], [0, 0]], delay=0.03))
    truth = arm.truth()
    ki, kr = np.array(truth["K_intrinsic"]), np.array(truth["K_reflex"])
    print(f"truth: K_intrinsic {np.round(ki, 1).tolist()} N/m, K_reflex {np.round(kr, 1).tolist()} N/m (curl "
          f"{kr[1, 0] - kr[0, 1]:.1f}), delay 30 ms")
    settings = [(delay, inst) for delay in (0.03, None) for inst in ("auto", "none")]
    z = {s: ([], [], []) for s in settings}
    t0 = time.perf_counter()
    for k in range(args.records):
        rec = arm.simulate(stochastic(0.002, 15.0, args.duration, seed=100 + k), seed=100 + k)
        for s in settings:
            fit = fit_cascade(rec, delay=s[0], instrument=s[1])
            z[s][0].append(((fit.matrix("K_i") - ki) / fit.matrix_se("K_i")).ravel())
            z[s][1].append(((fit.matrix("K_r") - kr) / fit.matrix_se("K_r")).ravel())
            z[s][2].append(1e3 * fit.delay)
    print(f"{args.records} records of {args.duration:g} s, {time.perf_counter() - t0:.0f} s; entries Kxx, Kxy, Kyx, Kyy")
    for (delay, inst), (zi, zr, d) in z.items():
        label = f"delay {'given' if delay else 'estimated'}, instrument {'command' if inst == 'auto' else 'none'}"
        print(f"{label}: delay {np.mean(d):.1f} +/- {np.std(d):.1f} ms")
        for name, v in (("K_i", np.array(zi)), ("K_r", np.array(zr))):
            print(f"  {name} z mean {np.round(v.mean(0), 2).tolist()}  RMS {np.round(np.sqrt((v**2).mean(0)), 2).tolist()}")


if __name__ == "__main__":
    main()

"""The IRF's calibration over three perturbation spectra (issue 30, item 2): the package's stochastic() (15 Hz),
an independent FFT-shaped Gaussian displacement with a 4th-order Butterworth magnitude at 10 Hz (exact spectral
derivatives, generated here), and a random-phase multisine; each fitted with and without the command as
instrument. Prints the mean and RMS of the standardised errors of every K and M entry over the records.

Measured (30 records of 60 s, 0.2 N and 20 um; 2-core machine): stochastic, command: K mean z within
+/- 0.40, RMS 0.89-1.03; M mean up to 0.46. Butterworth, command: Kxx +0.71, Mxx +1.09 (RMS 1.42), the
reviewer's finding; Butterworth without the command: z RMS 0.33-0.64 (SEs 2-3 times too large). A longer
--max-lag (0.1 s) halves the command's bias (Kxx +0.39, Mxx +0.53) but does not remove it, and leaves the
SEs without the command as they are. A multisine without the command: Kxx, Kyy 6.7-8.1 SE low and Mxx, Myy
10.8-13.4 SE low (the encoder noise's errors in variables, which the command removes: 0.19-0.22 with it).
Not fixed yet.

    python tests/benchmarks/bench_irf_spectra.py [--records 30] [--max-lag 0.05]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # many small problems: BLAS threads only contend

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

K = np.array([[320.0, -40.0], [-20.0, 210.0]])
B = np.array([[8.0, 1.0], [1.0, 6.0]])
M = np.array([[1.5, -0.3], [-0.3, 1.1]])
DURATION, RATE = 60.0, 1000.0


def butterworth_schedule(seed: int):
    """A Gaussian displacement whose spectrum is a 4th-order Butterworth magnitude at 10 Hz, 2 mm RMS per
    axis, with its exact spectral derivatives, on the phase labels of a stochastic() schedule."""
    from protocols import stochastic

    base = stochastic(0.002, 15.0, DURATION, seed=seed)
    rng = np.random.default_rng(seed)
    m = base.t.size
    f = np.fft.rfftfreq(m, 1.0 / RATE)
    shape = 1.0 / np.sqrt(1.0 + (f / 10.0) ** 8)
    shape[0] = 0.0
    X = (rng.standard_normal((f.size, 2)) + 1j * rng.standard_normal((f.size, 2))) * shape[:, None]
    w = 2j * np.pi * f[:, None]
    d, v, a = (np.fft.irfft(X * w**k, m, axis=0) for k in range(3))
    s = 0.002 / d.std(axis=0)
    return dataclasses.replace(base, displacement=d * s, velocity=v * s, acceleration=a * s,
                               options={"kind": "butterworth4", "seed": seed})


def main() -> None:
    from ident import fit_irf
    from protocols import multisine, stochastic
    from synthetic import LinearSubject, Noise

    ap = argparse.ArgumentParser()
    ap.add_argument("--records", type=int, default=30)
    ap.add_argument("--max-lag", type=float, default=0.05)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    spectra = {"stochastic 15 Hz": lambda s: stochastic(0.002, 15.0, DURATION, seed=s),
               "Butterworth-4 10 Hz": butterworth_schedule,
               "multisine 0.3-12 Hz": lambda s: multisine(rms=0.002, f_min=0.3, f_max=12.0, period=20.0, periods=3,
                                                          seed=s)}
    for label, make in spectra.items():
        for instrument in ("command", "none"):
            z = {"K": [], "M": []}
            for seed in range(args.records):
                rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.2, 20e-6)).simulate(make(seed), seed=seed + 11)
                fit = fit_irf(rec, instrument=instrument, max_lag=args.max_lag)
                z["K"].append((fit.K - K) / fit.K_se)
                z["M"].append((fit.M - M) / fit.M_se)
            parts = [f"{k} mean z {' '.join(f'{v:+.2f}' for v in np.mean(z[k], axis=0).ravel())}, RMS "
                     f"{' '.join(f'{v:.2f}' for v in np.sqrt(np.mean(np.square(z[k]), axis=0)).ravel())}" for k in "KM"]
            print(f"{label}, instrument {instrument}: " + "; ".join(parts), flush=True)


if __name__ == "__main__":
    main()

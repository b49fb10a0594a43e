"""The IRF's calibration over three perturbation spectra (issue 30, item 2), with the independent generator of
`tests/ident/spectra.py`: the package's stochastic() (10 Hz), a 4th-order Butterworth magnitude at 10 Hz and a
random-phase multisine; each fitted with and without the command as instrument. Prints the mean and RMS of the
standardised errors of every K, B and M entry over the records.

Measured (2-core machine, 100 records of 20 s, 0.2 N and 20 um; the suite's test_irf_spectra.py runs the same
rows): every entry's mean z within +/- 0.22 and RMS 0.87-1.26 on all three spectra, with the command and
without it (docs/validation.md, "The IRF across perturbation spectra", has the table). Before: with the
command the moments of the rank-truncated IRF put the Butterworth spectrum's Kxx +0.49, Mxx +0.59, Myy +0.66;
without it, the Butterworth spectrum's z RMS was 0.27-0.76 (a prewhitened HAC, SEs 2-3 times too large) and
the multisine's Kxx, Kyy -3.5 to -4.0 and Mxx, Myy -6.7 to -7.8 (errors in variables above the signal band).

    python tests/benchmarks/bench_irf_spectra.py [--records 100] [--duration 20] [--max-lag 0.05]
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # many small problems: BLAS threads only contend

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main() -> None:
    from ident import fit_irf
    from tests.ident.spectra import B, K, M, SPECTRA, record

    ap = argparse.ArgumentParser()
    ap.add_argument("--records", type=int, default=100)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--max-lag", type=float, default=0.05)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    for spectrum in SPECTRA:
        for instrument in ("command", "none"):
            fits = [fit_irf(record(spectrum, seed, duration=args.duration), instrument=instrument,
                            max_lag=args.max_lag) for seed in range(args.records)]
            parts = []
            for name, truth in (("K", K), ("B", B), ("M", M)):
                z = np.array([(getattr(f, name) - truth) / getattr(f, f"{name}_se") for f in fits])
                parts.append(f"{name} mean z {' '.join(f'{v:+.2f}' for v in z.mean(axis=0).ravel())}, RMS "
                             f"{' '.join(f'{v:.2f}' for v in np.sqrt(np.mean(z**2, axis=0)).ravel())}")
            print(f"{spectrum}, instrument {instrument}: " + "; ".join(parts), flush=True)


if __name__ == "__main__":
    main()

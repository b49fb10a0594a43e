"""The frequency response of a 10-minute 1 kHz recording: `fit_frf` against a hand-written csd loop.

Baseline: `scipy.signal.csd` called once per input-output pair (the four of displacement x, y against force
x, y; 4 s Hann segments, 50 % overlap, mean removed), which is the least any 2x2 Welch estimate needs.
`fit_frf` does everything from the recording: the displacement, force and command spectra (the command as
instrument), coherence, bands and the parametric K, B, M fit. Printed: the best of 5 times, their ratio
(target <= 1.5x) and each one's peak traced memory (tracemalloc) against the recording's arrays.

    python tests/benchmarks/bench_frf.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import sys
import tracemalloc
from pathlib import Path

import numpy as np
from scipy import signal

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests.benchmarks, when run as a script
from tests.benchmarks.bench_dynamic_fit import best  # noqa: E402  (best of 5 wall-clock times)


def peak_bytes(fn) -> int:
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    args = ap.parse_args()
    from ident import fit_frf
    from protocols import stochastic
    from synthetic import LinearSubject, Noise

    sched = stochastic(rms=0.002, bandwidth=10.0, duration=args.minutes * 60, seed=0)
    subject = LinearSubject(K=[[320, -40], [-20, 210]], B=[[8, 1], [1, 6]], M=[[1.5, -0.3], [-0.3, 1.1]],
                            noise=Noise(0.2, 20e-6))
    rec = subject.simulate(sched, seed=1)
    nperseg = int(4.0 * rec.rate)

    def baseline():
        d = rec.position - rec.position.mean(axis=0)
        return [signal.csd(d[:, k], rec.force[:, i], fs=rec.rate, nperseg=nperseg, noverlap=nperseg // 2,
                           window="hann", detrend="constant")[1] for k in range(2) for i in range(2)]

    def ours():
        return fit_frf(rec)

    t_base, t_ours = best(baseline), best(ours)
    data = rec.t.nbytes + rec.position.nbytes + rec.force.nbytes + rec.commanded.nbytes
    m_base, m_ours = peak_bytes(baseline), peak_bytes(ours)
    fit = ours()
    print(f"{rec.n_samples} samples ({args.minutes:g} min at {rec.rate:g} Hz); K = {np.round(fit.K, 1).tolist()} N/m")
    print(f"scipy.signal.csd, one call per input-output pair (4 calls): {1e3 * t_base:8.1f} ms, "
          f"peak {m_base / 2**20:6.1f} MiB")
    print(f"springlike fit_frf (spectra of d, f and command, bands, fit): {1e3 * t_ours:8.1f} ms, "
          f"peak {m_ours / 2**20:6.1f} MiB")
    print(f"ratio: {t_ours / t_base:.2f} (target <= 1.5); the recording's arrays: {data / 2**20:.1f} MiB")


if __name__ == "__main__":
    main()

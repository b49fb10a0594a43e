"""Seeded cases for the Kalman K(t)'s calibration, shared by tests/ident/test_kalman.py and
`tests/benchmarks/bench_kalman_calibration.py`.

Each case simulates a linear subject under a Gaussian perturbation (3 mm RMS to 8 Hz) with 20 um
encoder noise, fits `fit_kalman` and returns, over the instants 1 s from either end, whether each
entry's 95 % band held the truth, the standardised errors, and the smoothed Kxx(t)'s range:

- ``ramp``: K rising from 200 to 600 N/m (isotropic) over the record, white 0.2 N force noise;
- ``coloured``: a constant K, 0.2 N force noise low-passed at 5 Hz;
- ``anisotropic``: a constant K, white force noise of 0.4 N on x and 0.05 N on y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident import fit_kalman
from protocols import Recording, stochastic
from synthetic import LinearSubject, Noise

K = np.array([[300.0, 20.0], [20.0, 220.0]])
B = np.eye(2) * 5.0
M = np.eye(2) * 1.2
CASES = ("ramp", "coloured", "anisotropic")


@dataclass
class KalmanOutcome:
    inside: np.ndarray  # (m, 2, 2) band held the truth, per instant
    z: np.ndarray  # (m, 2, 2) (estimate - truth) / SE
    kxx_range: float  # range of the smoothed Kxx(t) / the true mean Kxx
    fit: object


def recording(case: str, seed: int, duration: float) -> tuple[Recording, LinearSubject]:
    sched = stochastic(rms=0.003, bandwidth=8.0, duration=duration, taper=0.5, baseline=0.001, rest=0.001,
                       seed=seed)
    if case == "ramp":
        subject = LinearSubject(K=np.eye(2) * 200, K_final=np.eye(2) * 600, B=B, M=M, noise=Noise(0.2, 20e-6))
    elif case == "coloured":
        subject = LinearSubject(K=K, B=B, M=M, noise=Noise(0.2, 20e-6, force_bandwidth=5.0))
    elif case == "anisotropic":
        subject = LinearSubject(K=K, B=B, M=M, noise=Noise(0.0, 20e-6))
    else:
        raise ValueError(case)
    rec = subject.simulate(sched, seed=10_000 + seed)
    if case == "anisotropic":
        extra = np.random.default_rng(77_000 + seed).standard_normal(rec.force.shape) * [0.4, 0.05]
        rec = Recording(t=rec.t, position=rec.position, force=rec.force + extra, commanded=rec.commanded,
                        epoch=rec.epoch, phase=rec.phase, metadata=rec.metadata)
    return rec, subject


def truth_at(rec: Recording, t: np.ndarray) -> np.ndarray:
    kt = np.array(rec.metadata["truth"]["K_t"])
    return np.stack([np.interp(t, kt[:, 0], kt[:, 1 + k]) for k in range(4)], axis=1).reshape(-1, 2, 2)


def run(case: str, seed: int, duration: float = 10.0, **options) -> KalmanOutcome:
    rec, subject = recording(case, seed, duration)
    fit = fit_kalman(rec, **options)
    truth = truth_at(rec, fit.t) if case == "ramp" else np.broadcast_to(subject.K, fit.K_t.shape)
    sel = (fit.t >= fit.t[0] + 1.0) & (fit.t <= fit.t[-1] - 1.0)
    lo, hi = fit.bands(0.05)
    inside = (lo[sel] <= truth[sel]) & (truth[sel] <= hi[sel])
    z = (fit.K_t[sel] - truth[sel]) / fit.K_t_se[sel]
    kxx = fit.K_t[sel, 0, 0]
    return KalmanOutcome(inside=inside, z=z, kxx_range=float(np.ptp(kxx) / truth[sel, 0, 0].mean()), fit=fit)

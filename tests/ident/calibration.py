"""Seeded Monte Carlo of the static fit's inference, shared by the suite's calibration tests and
`tests/benchmarks/bench_calibration.py` (which runs it at >= 2000 fits per case).

Each experiment draws a symmetric subject's recording through a ramp-and-hold protocol, with one of
the conditions of real subjects, fits it, and records whether the 5 % curl test rejected, whether each
95 % interval covered the truth, and the reported curl SE.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident import fit_static
from protocols import Recording, ramp_and_hold
from synthetic import LinearSubject, Noise

KS = np.array([[320.0, -45.0], [-45.0, 210.0]])
B = np.eye(2) * 5.0
M = np.eye(2) * 1.0

#: condition -> (force noise SD x, y in N, cross-row correlation, stiffness CV)
CONDITIONS = {
    "isotropic": (0.1, 0.1, 0.0, 0.0),
    "anisotropic 10:1": (0.3, 0.03, 0.0, 0.0),
    "correlation 0.9": (0.1, 0.1, 0.9, 0.0),
    "cv 0.03": (0.1, 0.1, 0.0, 0.03),
    "cv 0.1": (0.1, 0.1, 0.0, 0.1),
    "t3 epoch offsets": (0.1, 0.1, 0.0, 0.0),
}
#: condition -> SD (N) of a per-epoch force offset over each hold, t-distributed with 3 df (scaled to that SD):
#: heavy-tailed epoch errors, which the working model (Gaussian) does not describe (issue 30, item 6)
EPOCH_OFFSETS = {"t3 epoch offsets": 0.1}
#: epochs -> repetitions of 8 directions
EPOCHS = {8: 1, 16: 2, 40: 5}


def schedule(n_epochs: int):
    return ramp_and_hold(directions=8, repetitions=EPOCHS[n_epochs], seed=0)


def recording(condition: str, n_epochs: int, seed: int, *, sched=None) -> Recording:
    sx, sy, corr, cv = CONDITIONS[condition]
    sched = schedule(n_epochs) if sched is None else sched
    rec = LinearSubject(K=KS, B=B, M=M, noise=Noise(0.0, 20e-6, stiffness_cv=cv)).simulate(sched, seed=seed)
    rng = np.random.default_rng(10_000_019 + seed)
    z = rng.standard_normal(rec.force.shape)
    noise = np.column_stack([sx * z[:, 0], sy * (corr * z[:, 0] + np.sqrt(1 - corr**2) * z[:, 1])])
    if condition in EPOCH_OFFSETS:  # t3 has variance 3: scaled to the SD asked
        hold = rec.phase == "hold"
        for e in np.unique(rec.epoch[rec.epoch >= 0]):
            where = hold & (rec.epoch == e)
            noise[where] += EPOCH_OFFSETS[condition] * rng.standard_t(3, 2) / np.sqrt(3.0)
    return Recording(t=rec.t, position=rec.position, force=rec.force + noise, commanded=rec.commanded,
                     epoch=rec.epoch, phase=rec.phase, metadata=rec.metadata)


@dataclass
class Outcome:
    reject: np.ndarray  # (reps,) curl test rejected at 5 %
    cover: np.ndarray  # (reps, 2, 2) 95 % CI of each entry covered the truth
    curl_cover: np.ndarray  # (reps,)
    curl: np.ndarray  # (reps,) estimates
    curl_se: np.ndarray  # (reps,) reported SEs

    @property
    def size(self) -> float:
        return float(self.reject.mean())

    @property
    def sd_over_se(self) -> float:
        """Empirical SD of the curl over the RMS of its reported SE (1 when calibrated)."""
        return float(self.curl.std(ddof=1) / np.sqrt(np.mean(self.curl_se**2)))


def run(condition: str, n_epochs: int, reps: int, *, seed0: int = 0, **fit_options) -> Outcome:
    sched = schedule(n_epochs)
    rej, cov, ccov, curl, se = [], [], [], [], []
    for s in range(seed0, seed0 + reps):
        fit = fit_static(recording(condition, n_epochs, s, sched=sched), **fit_options)
        p, (lo, hi) = fit.curl_test(0.05)
        ci = fit.conf_int(0.05)
        rej.append(p < 0.05)
        cov.append((ci[..., 0] <= KS) & (KS <= ci[..., 1]))
        ccov.append(lo <= 0.0 <= hi)
        curl.append(fit.curl)
        se.append(fit.curl_se)
    return Outcome(np.array(rej), np.array(cov), np.array(ccov), np.array(curl), np.array(se))

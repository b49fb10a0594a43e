"""Seeded Monte Carlo of the 3-D static fit's joint curl test (Ka = 0: three contrasts), shared by the suite's
calibration test and `tests/benchmarks/bench_curl_3d.py` (which tables its size and power at >= 2000 fits).

Each experiment draws a subject with a symmetric 3x3 K (or one with a curl of a given ||Ka||/||Ks||) through a
ramp-and-hold protocol along the cube's diagonals, under one of the conditions of real subjects (the 2-D
calibration's: anisotropic force noise, trial-to-trial stiffness variability), fits it, and records the joint
test's p-value and whether each 95 % interval of K covered the truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident import fit_static
from protocols import Recording, ramp_and_hold
from synthetic import LinearSubject, Noise

KS = np.array([[320.0, -45.0, 20.0], [-45.0, 210.0, 10.0], [20.0, 10.0, 260.0]])
B = np.eye(3) * 5.0
M = np.eye(3) * 1.0

#: condition -> (force noise SD x, y, z in N, stiffness CV)
CONDITIONS = {
    "isotropic": ((0.1, 0.1, 0.1), 0.0),
    "anisotropic 10:1": ((0.3, 0.03, 0.1), 0.0),
    "cv 0.1": ((0.1, 0.1, 0.1), 0.1),
    "cv 0.1, anisotropic": ((0.3, 0.03, 0.1), 0.1),
}


def schedule(n_epochs: int):
    """Ramp-and-hold along the cube's eight diagonals, `n_epochs` / 8 repetitions."""
    return ramp_and_hold(dof=3, directions="diagonals", repetitions=n_epochs // 8, seed=0)


def with_curl(ratio: float) -> np.ndarray:
    """KS plus an antisymmetric part of ||Ka||_F / ||Ks||_F = ratio, its axial vector along (1, 2, 3)."""
    w = np.array([1.0, 2.0, 3.0])
    ka = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    ka *= ratio * np.linalg.norm(KS) / np.linalg.norm(ka)
    return KS + ka


def recording(condition: str, n_epochs: int, seed: int, *, K=KS, sched=None) -> Recording:
    sds, cv = CONDITIONS[condition]
    sched = schedule(n_epochs) if sched is None else sched
    rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.0, 20e-6, stiffness_cv=cv)).simulate(sched, seed=seed)
    rng = np.random.default_rng(20_000_003 + seed)
    noise = rng.standard_normal(rec.force.shape) * np.asarray(sds)
    return Recording(t=rec.t, position=rec.position, force=rec.force + noise, commanded=rec.commanded,
                     epoch=rec.epoch, phase=rec.phase, metadata=rec.metadata)


@dataclass
class Outcome:
    p: np.ndarray  # (reps,) the joint test's p-value
    p_f: np.ndarray  # (reps,) the same W against F(3, n - 3) (the plausible wrong reference)
    cover: np.ndarray  # (reps, 3, 3) 95 % CI of each entry covered the truth

    def size(self, alpha: float = 0.05) -> float:
        return float(np.mean(self.p < alpha))

    def size_f(self, alpha: float = 0.05) -> float:
        return float(np.mean(self.p_f < alpha))


def run(condition: str, n_epochs: int, reps: int, *, seed0: int = 0, K=KS, **fit_options) -> Outcome:
    from scipy import stats

    from ident.wald import wald_statistic

    sched = schedule(n_epochs)
    ps, pf, cov = [], [], []
    for s in range(seed0, seed0 + reps):
        fit = fit_static(recording(condition, n_epochs, s, K=K, sched=sched), **fit_options)
        p, _ = fit.curl_test(0.05)
        ci = fit.conf_int(0.05)
        w = wald_statistic(np.asarray(fit.curl), fit.curl_cov)
        ps.append(p)
        pf.append(float(stats.f.sf(w / 3.0, 3, max(fit.df_resid, 1))))
        cov.append((ci[..., 0] <= K) & (K <= ci[..., 1]))
    return Outcome(np.array(ps), np.array(pf), np.array(cov))

import numpy as np
import pytest

from ident import fit_ensemble
from protocols import DesignError, stochastic
from synthetic import LinearSubject, Noise

B = np.eye(2) * 5.0
M = np.eye(2) * 1.2


def _truth_at(rec, t):
    kt = np.array(rec.metadata["truth"]["K_t"])
    return np.stack([np.interp(t, kt[:, 0], kt[:, 1 + k]) for k in range(4)], axis=1).reshape(-1, 2, 2)


def test_ensemble_regression_across_trials():
    """20 trials, each with its own random perturbation and the same K(t) course."""
    sched = stochastic(rms=0.003, bandwidth=8.0, duration=2.0, taper=0.2, baseline=0.3, rest=0.3, seed=0)
    trials = []
    for r in range(20):
        s = stochastic(rms=0.003, bandwidth=8.0, duration=2.0, taper=0.2, baseline=0.3, rest=0.3, seed=100 + r)
        trials.append(LinearSubject(K=np.eye(2) * 250, K_final=np.eye(2) * 450, B=B, M=M,
                                    noise=Noise(0.1, 20e-6)).simulate(s, seed=r))
    fit = fit_ensemble(trials, before=0.0, after=2.2)
    onset = sched.epochs[0].onset
    truth = _truth_at(trials[0], fit.t + onset)
    mid = (fit.t > 0.3) & (fit.t < 2.0)
    err = fit.K_t[mid] - truth[mid]
    assert np.sqrt(np.mean(err[:, 0, 0] ** 2)) < 0.15 * 350
    # the trend is recovered: a straight-line fit of Kxx(t) has the true slope within 20 %
    slope = np.polyfit(fit.t[mid], fit.K_t[mid, 0, 0], 1)[0]
    true_slope = (450 - 250) / (sched.t[-1] - sched.t[0])
    assert slope == pytest.approx(true_slope, rel=0.2)
    with pytest.raises(DesignError, match="at least 8"):
        fit_ensemble(trials[:5])


@pytest.mark.parametrize("n_trials, lo, hi", [(8, 0.92, 0.98), (20, 0.92, 0.98)])
def test_ensemble_bands_cover_95_percent(n_trials, lo, hi):
    """Constant K, 50 ensembles of `n_trials` trials, bands at 11 instants each: t(R - 7) quantiles cover
    95 %; normal quantiles would cover about 0.70 with 8 trials and 0.92 with 20."""
    K = np.array([[300.0, 20.0], [20.0, 220.0]])
    inside = []
    for rep in range(50):
        trials = [LinearSubject(K=K, B=B, M=M, noise=Noise(0.1, 20e-6)).simulate(
            stochastic(rms=0.003, bandwidth=8.0, duration=0.6, taper=0.1, baseline=0.25, rest=0.25,
                       seed=1000 * rep + r), seed=1000 * rep + r) for r in range(n_trials)]
        fit = fit_ensemble(trials, before=0.0, after=0.6)
        lo_b, hi_b = fit.bands(0.05)
        pick = np.linspace(0, fit.t.size - 1, 11).astype(int)
        inside.append((lo_b[pick] <= K) & (K <= hi_b[pick]))
        assert fit.df == n_trials - 7
    cover = np.mean(inside)
    assert lo <= cover <= hi, cover

"""Two-sided impulse response of the impedance: rank by MDL, and K, B, M from its moments."""

import numpy as np
import pytest

from ident import fit_irf, remove_handle_mass
from ident.frequency.irf import mdl_rank
from protocols import DesignError, RecordingError, stochastic
from synthetic import LinearSubject, Noise

from .closed_loop import B, K, M

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("irf")


def _rec(seed, noise, duration=60.0):
    sched = stochastic(rms=0.002, bandwidth=10.0, duration=duration, seed=seed)
    return LinearSubject(K=K, B=B, M=M, noise=noise).simulate(sched, seed=100 + seed)


def test_mdl_rank_stops_where_the_residual_stops_falling():
    rss = np.array([100.0, 10.0, 1.0, 0.999, 0.998, 0.997])
    assert mdl_rank(rss, 1000) == 3


def test_noise_free_moments_give_k_b_m():
    fit = fit_irf(_rec(0, Noise(0.0, 0.0)))
    assert np.max(np.abs(fit.K - K)) < 0.01 * np.abs(K).max()
    assert np.max(np.abs(fit.B - B)) < 0.02 * np.abs(B).max()
    assert np.max(np.abs(fit.M - M)) < 0.01 * np.abs(M).max()
    assert fit.vaf > 99.9 and fit.lags_s[0] == pytest.approx(-0.05) and fit.lags_s[-1] == pytest.approx(0.05)
    # K, fitted to the IRF's response in the command's band, is also the IRF's area, Z(0)
    np.testing.assert_allclose(fit.h.sum(axis=0) / fit.rate, fit.K, rtol=1e-4)


def _z_scores(seeds, noise, instrument):
    z = {name: [] for name in "KBM"}
    for seed in seeds:
        fit = fit_irf(_rec(seed, noise), instrument=instrument)
        assert fit.instrument == instrument
        for name, truth in (("K", K), ("B", B), ("M", M)):
            z[name].append((getattr(fit, name) - truth) / getattr(fit, f"{name}_se"))
    return {name: np.array(v) for name, v in z.items()}


@pytest.mark.parametrize("instrument", ["none", "command"])
def test_sixty_micrometres_of_encoder_noise_bias_neither_fit(instrument):
    """60 um of encoder noise, 20 records of 60 s: every entry's mean standardised error within 0.6 (a mean of
    20 has SD 0.22) and K, B, M's pooled RMS within 0.8-1.25, with the command as instrument and without it.
    Without it, least squares on the measured displacement sees the noise in its regressors; the moments of
    that IRF (the method before) put K's diagonal about 11 SE and M's 24 SE low. Weighted by the measured
    position in its clean band (`CLEAN_BAND_SNR`), K, B, M are 0.52 SE off at most, RMS 0.99-1.11."""
    z = _z_scores(range(20), Noise(0.2, 60e-6), instrument)
    for name, v in z.items():
        assert np.all(np.abs(v.mean(axis=0)) < 0.6), (instrument, name, v.mean(axis=0))
        assert 0.8 <= np.sqrt(np.mean(v**2)) <= 1.25, (instrument, name, np.sqrt(np.mean(v**2)))


@pytest.fixture(scope="module")
def iv_fits():
    """60 instrumented fits of 60 s records, 0.2 N and 20 um (the docs' default). 60 rather than 30: with K, B,
    M from the IRF's band fit, seeds 0-29 alone gave B's pooled RMS 1.18 and seeds 30-89 0.87-1.06 (the RMS of
    4 x 30 standardised errors has an SD of about 0.07)."""
    return [fit_irf(_rec(seed, Noise(0.2, 20e-6)), instrument="command") for seed in range(60)]


def test_instrumented_irf_bounds_cover_its_expectation(iv_fits):
    """The bounds on h itself: over the 60 fits (rank 18 in every one) each fit's 95 % bounds hold the
    Monte Carlo mean of h at 0.93-0.97 of the lags and entries, and (h - mean) / h_se has RMS 0.9-1.1
    (measured 0.961 and 0.98; with h_se halved the coverage was 0.71 over 30)."""
    h = np.array([f.h for f in iv_fits])
    mean = h.mean(axis=0)
    inside = [(lo <= mean) & (mean <= hi) for lo, hi in (f.bounds() for f in iv_fits)]
    assert 0.93 <= np.mean(inside) <= 0.97, np.mean(inside)
    rms = np.sqrt(np.mean(((h - mean) / np.array([f.h_se for f in iv_fits])) ** 2))
    assert 0.9 <= rms <= 1.1, rms


def test_instrumented_standard_errors_are_calibrated(iv_fits):
    """0.2 N and 20 um (the docs' default), 60 records of 60 s: the instrumented IRF's standardised
    errors of K, B and M have RMS 0.85-1.15 and means within 0.5 (measured 0.98-1.07; the least-squares
    IRF's prewhitened HAC gave 0.83-0.94 with K's diagonal 0.36-0.5 SE low; an iid covariance or a
    prewhitened HAC of the scores in place of the conditional one fail this)."""
    z = {name: np.array([(getattr(f, name) - truth) / getattr(f, f"{name}_se") for f in iv_fits])
         for name, truth in (("K", K), ("B", B), ("M", M))}
    for name, v in z.items():
        assert 0.85 <= np.sqrt(np.mean(v**2)) <= 1.15, (name, np.sqrt(np.mean(v**2)))
        assert np.all(np.abs(v.mean(axis=0)) < 0.5), (name, v.mean(axis=0))


def test_noisy_recovery_within_its_bounds():
    """0.2 N and 20 um, least squares on the measured displacement: every K, B, M entry within 4 SE."""
    fit = fit_irf(_rec(1, Noise(0.2, 20e-6)), instrument="none")
    for name, truth in (("K", K), ("B", B), ("M", M)):
        assert np.all(np.abs(getattr(fit, name) - truth) < 4 * getattr(fit, f"{name}_se")), name
    lo, hi = fit.bounds()
    assert np.all(lo <= fit.h) and np.all(fit.h <= hi)
    out = fit.to_dict()
    assert np.array(out["irf"]).shape == (fit.lags_s.size, 2, 2) and out["method"] == "irf"


def test_bad_options():
    rec = _rec(0, Noise(0.2, 20e-6), duration=20.0)
    with pytest.raises(DesignError, match="'max_lag'"):
        fit_irf(rec, max_lag=0.0)
    with pytest.raises(RecordingError, match="too few"):
        fit_irf(rec, max_lag=0.9)
    fit = fit_irf(rec)
    hand = remove_handle_mass(fit, 0.2)  # M from the second moment loses the handle; h and K are as fitted
    np.testing.assert_allclose(hand.M, fit.M - 0.2 * np.eye(2))
    np.testing.assert_array_equal(hand.K, fit.K)
    np.testing.assert_array_equal(hand.h, fit.h)
    assert hand.metadata["handle_mass_kg"] == 0.2


def test_instrumented_irf_of_a_multisine_keeps_only_strong_directions():
    """A multisine's lagged command has singular values falling to 1e-11 of the largest past its band; MDL
    alone kept 28 of its 42 directions on a simulated arm, which made A = U_r^T X V_r singular to 1e-12 and
    the SEs 0 or hundreds of N/m. The first-stage F rule keeps the strong ones: SEs finite and positive,
    K, B, M within 4 SE of a linear subject's truth."""
    from protocols import multisine

    rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.2, 20e-6)).simulate(multisine(seed=3), seed=4)
    fit = fit_irf(rec, instrument="command")
    for name, truth in (("K", K), ("B", B), ("M", M)):
        se = getattr(fit, f"{name}_se")
        assert np.all(np.isfinite(se) & (se > 0)), (name, se)
        assert np.all(np.abs(getattr(fit, name) - truth) < 4 * se), (name, getattr(fit, name), se)

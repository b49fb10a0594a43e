"""Issue 30, item 3: the dynamic fit under a periodic force drift. Its SEs held, but the df of its t intervals,
Bartlett's n / (1 + 2 sum rho^2) - p over the residuals' autocorrelations, fell to 1 on every record (a
sinusoid's autocorrelation stays near +/- 1 over the hundreds of lags the HAC then takes), so the intervals
were +/- 12.7 SE. Taking the residuals' spectral lines out for the df only (`ident.hac.without_lines`) left the
intervals conservative (0.972-0.984): a line's share of the error is bounded, the t ratio lighter-tailed than
normal. The lines are now fitted as nuisance cosines and sines (`DynamicFit.drift_lines_hz`). The records are
the independent generator's (tests/ident/spectra.py).
"""

import numpy as np
import pytest
from scipy import signal, stats

from ident import fit_dynamic, fit_irf
from ident.hac import without_lines
from protocols import Recording
from tests.ident.spectra import K, M, record


def _drifting(seed: int, amplitude: float = 1.5, spectrum: str = "stochastic") -> Recording:
    """The generator's record of one spectrum with `amplitude` N of 1 Hz drift on each force row."""
    rec = record(spectrum, seed, duration=20.0)
    phase = np.random.default_rng([777, seed]).uniform(0.0, 2.0 * np.pi, 2)
    drift = amplitude * np.sin(2.0 * np.pi * 1.0 * rec.t[:, None] + phase)
    return Recording(t=rec.t, position=rec.position, force=rec.force + drift, commanded=rec.commanded,
                     metadata=rec.metadata)


@pytest.mark.parametrize("spectrum", ["stochastic", "butterworth"])
def test_a_periodic_drift_is_fitted_and_the_intervals_cover(spectrum):
    """100 records with 1.5 N of 1 Hz drift (0.2 N white noise), instrumented, on two spectra: the drift is found
    at 1 Hz on every record, every df is at least 100, K's and M's pooled z RMS is within [0.9, 1.1] and the t
    intervals' pooled coverage within the issue's 0.95 +/- 0.015. Measured: 0.950 (stochastic) and 0.944
    (Butterworth), 0.955 and 0.949 on seeds 1000-1099; the df 268-311 at the least. With the lines taken out for
    the df only, the coverage was 0.972-0.984 (df 34-45 at the least) and this test fails; with no line handling
    the df was 1. (40 records cannot tell the two apart: 0.931 and 0.953 against 0.959 and 0.966.)"""
    z, inside, dfs = [], [], []
    for seed in range(100):
        fit = fit_dynamic(_drifting(seed, spectrum=spectrum))
        assert len(fit.drift_lines_hz) == 1 and abs(fit.drift_lines_hz[0] - 1.0) < 0.01, fit.drift_lines_hz
        assert "1 spectral line of drift in the force, at 1 Hz, fitted as nuisance" in fit.cov_type, fit.cov_type
        zs = np.r_[((fit.K - K) / fit.K_se).ravel(), ((fit.M - M) / fit.M_se).ravel()]
        z.append(zs)
        inside.append(np.abs(zs) <= stats.t.ppf(0.975, fit.df))
        dfs.append(fit.df)
    assert min(dfs) >= 100, min(dfs)
    rms = np.sqrt(np.mean(np.square(z)))
    assert 0.9 <= rms <= 1.1, rms
    assert 0.935 <= np.mean(inside) <= 0.965, np.mean(inside)


def test_the_drift_costs_little_precision():
    """Fitted as nuisance, 1.5 N of 1 Hz drift leaves the SEs of K and M within 15 % of the same records' without
    it (12 records; measured median ratio 1.02-1.04 per entry). Left in the residuals, it made them 35-66 times
    larger."""
    ratios = []
    for seed in range(12):
        with_drift, without = fit_dynamic(_drifting(seed)), fit_dynamic(record("stochastic", seed, duration=20.0))
        ratios.append(np.r_[(with_drift.K_se / without.K_se).ravel(), (with_drift.M_se / without.M_se).ravel()])
    assert np.all(np.median(ratios, axis=0) <= 1.15), np.median(ratios, axis=0)


def test_without_the_drift_the_df_is_unchanged():
    """No line, no change: the df is Bartlett's on the residuals themselves (no line is looked for above n / 4)."""
    fit = fit_dynamic(record("stochastic", 3, duration=20.0))
    assert "spectral line" not in fit.cov_type and fit.drift_lines_hz == () and fit.df > 500


def test_lines_are_found_and_continuous_spectra_are_not_lines():
    """A sinusoid at a fractional bin is taken out to the noise (its frequency within a bin of the peak's, by
    least squares); 150 records each of white noise, 8th-order low-passed noise and a double random walk
    (1 / f^4) hold no line."""
    rng = np.random.default_rng(0)
    n = 1610
    steps = np.arange(n)
    for bins in (22.37, 40.5, 300.9):
        e = 1.5 * np.sin(2 * np.pi * bins * steps / n + 0.3)[:, None] + 0.03 * rng.standard_normal((n, 2))
        clean, found = without_lines(e)
        assert found == 1 and np.all(clean.std(axis=0) < 0.033), (bins, found, clean.std(axis=0))
    sos = signal.butter(8, 0.1, output="sos")
    for _ in range(150):
        w = rng.standard_normal((n, 2))
        for series in (w, signal.sosfilt(sos, w, axis=0), np.cumsum(np.cumsum(w, axis=0), axis=0)):
            assert without_lines(series)[1] == 0


def test_a_line_as_small_as_the_noise_is_found():
    """The threshold's place from above: a sinusoid of amplitude 0.03 in white noise of SD 0.03 (its periodogram
    peak some 400 times the median of its neighbours) is found in 50 of 50 draws at the threshold of 100, and in
    none at 1000, so a threshold 10 times too high fails here; from below, the continuous spectra above hold no
    line."""
    rng = np.random.default_rng(5)
    n = 1610
    steps = np.arange(n)
    for rep in range(50):
        e = 0.03 * np.sin(2 * np.pi * 40.5 * steps / n + rep)[:, None] + 0.03 * rng.standard_normal((n, 2))
        assert without_lines(e)[1] >= 1, rep


@pytest.mark.parametrize("amplitude", [0.5, 3.0])
def test_the_line_is_found_at_other_amplitudes(amplitude):
    fit = fit_dynamic(_drifting(7, amplitude))
    assert len(fit.drift_lines_hz) == 1 and abs(fit.drift_lines_hz[0] - 1.0) < 0.01 and fit.df >= 100, \
        (fit.cov_type, fit.df)


@pytest.mark.parametrize("spectrum", ["stochastic", "butterworth"])
def test_the_irf_fits_the_drift_too(spectrum):
    """The instrumented IRF under the same drift, 40 records per spectrum: the line found at 1 Hz on every record,
    the K and M t intervals' pooled coverage within [0.93, 0.97] and their z RMS within [0.9, 1.1] (60 records:
    0.952 and 0.954, against 0.954 and 0.960 on the same records without the drift), and on the first 8 records
    the SEs within 25 % of the drift-free ones (measured median ratio 1.02 and 1.01; left in the residuals, the
    drift made them 43 times larger, while the intervals still covered 0.942)."""
    z, inside, ratios = [], [], []
    for seed in range(40):
        fit = fit_irf(_drifting(seed, spectrum=spectrum))
        assert len(fit.drift_lines_hz) >= 1 and abs(fit.drift_lines_hz[0] - 1.0) < 0.01, fit.drift_lines_hz
        zs = np.r_[((fit.K - K) / fit.K_se).ravel(), ((fit.M - M) / fit.M_se).ravel()]
        z.append(zs)
        inside.append(np.abs(zs) <= stats.t.ppf(0.975, fit.df))
        if seed < 8:
            clean = fit_irf(record(spectrum, seed, duration=20.0))
            ratios.append(np.r_[(fit.K_se / clean.K_se).ravel(), (fit.M_se / clean.M_se).ravel()])
    assert np.median(ratios) <= 1.25, np.median(ratios)
    rms = np.sqrt(np.mean(np.square(z)))
    assert 0.9 <= rms <= 1.1, rms
    assert 0.93 <= np.mean(inside) <= 0.97, np.mean(inside)


def test_the_irf_keeps_its_df_on_a_multisine_under_drift():
    """The partialled cosine over a fractional number of cycles is not centred; the IRF has no intercept, so the
    constant is partialled with the lines. Without it the residuals took a mean, their autocorrelation never died
    out, and the df of a multisine record under the drift fell to 15-20 (472 without the drift). Measured with
    it: 118-470 on the first 8 records."""
    dfs = [fit_irf(_drifting(seed, spectrum="multisine")).df for seed in range(8)]
    assert min(dfs) >= 60 and np.median(dfs) >= 150, dfs


def _in_holds(rec: Recording, amplitude: float, seed: int) -> Recording:
    """The record with `amplitude` N of 1 Hz drift on each force row and phase labels of a 4 s cycle (ramp 0.25 s,
    hold 2.5 s, return 0.25 s, rest 1 s), for a fit of the holds alone (`phases=("hold",)`)."""
    c = rec.t % 4.0
    phase = np.where(c < 0.25, "ramp", np.where(c < 2.75, "hold", np.where(c < 3.0, "return", "rest")))
    ph = np.random.default_rng([777, seed]).uniform(0.0, 2.0 * np.pi, 2)
    drift = amplitude * np.sin(2.0 * np.pi * 1.0 * rec.t[:, None] + ph)
    return Recording(t=rec.t, position=rec.position, force=rec.force + drift, commanded=rec.commanded, phase=phase,
                     metadata=rec.metadata)


def test_a_drift_in_a_fit_of_some_phases_is_fitted_at_the_samples_places():
    """The holds alone (2.5 s of every 4 s), 1.5 N of 1 Hz drift, 60 records per spectrum: the kept samples are not
    evenly spaced, so the drift is no line in their index, and the df stayed at 1. It is now searched on the
    thinned rate's grid, with zeros in the gaps (the gaps' sidelobes taken out with the candidate before its
    ratio is judged), and fitted at the samples' own times: one line within 0.01 Hz of 1 Hz on every record,
    none on the same records without the drift, every df at least 100 (152 at the least), and the t intervals'
    coverage within 0.02 of the same records' without the drift (0.948 and 0.942 against 0.938 and 0.942) and
    within 0.95 +/- 0.02 pooled. Without the search at the samples' places the df is 1; with the candidate
    chosen by its ratio, or the sidelobes left in the median, lines are missed (on 4 and 19 of 100 stochastic
    records)."""
    cover, base_cover, dfs = {}, {}, []
    for spectrum in ("stochastic", "butterworth"):
        inside, base = [], []
        for seed in range(60):
            rec = record(spectrum, seed, duration=20.0)
            fit = fit_dynamic(_in_holds(rec, 1.5, seed), phases=("hold",))
            clean = fit_dynamic(_in_holds(rec, 0.0, seed), phases=("hold",))
            assert len(fit.drift_lines_hz) == 1 and abs(fit.drift_lines_hz[0] - 1.0) < 0.01, fit.drift_lines_hz
            assert clean.drift_lines_hz == (), clean.drift_lines_hz
            dfs.append(fit.df)
            for f, out in ((fit, inside), (clean, base)):
                zs = np.r_[((f.K - K) / f.K_se).ravel(), ((f.M - M) / f.M_se).ravel()]
                out.append(np.abs(zs) <= stats.t.ppf(0.975, f.df))
        cover[spectrum], base_cover[spectrum] = float(np.mean(inside)), float(np.mean(base))
    assert min(dfs) >= 100, min(dfs)
    for spectrum in cover:
        assert abs(cover[spectrum] - base_cover[spectrum]) <= 0.02, (cover, base_cover)
    assert abs(np.mean(list(cover.values())) - 0.95) <= 0.02, (cover, base_cover)

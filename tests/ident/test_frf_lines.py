"""The frequency response of a multisine at its excited lines (ident.frequency.lines): issue 12's multisine
targets, on linear subjects with known K, B, M."""

import numpy as np
import pytest

from ident import fit_dynamic, fit_frf
from protocols import DesignError, RecordingError, multisine, stochastic
from synthetic import LinearSubject, Noise

from . import closed_loop

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("frf_lines")

K, B, M = closed_loop.K, closed_loop.B, closed_loop.M


def _rec(seed, noise=Noise(0.2, 20e-6), **options):
    return LinearSubject(K=K, B=B, M=M, noise=noise).simulate(multisine(seed=seed, **options), seed=100 + seed)


def _true_z(f):
    w = 2 * np.pi * f
    return K[None] + 1j * w[:, None, None] * B[None] - (w**2)[:, None, None] * M[None]


def test_noise_free_lines_give_k_b_m_exactly_and_z_to_the_interpolation():
    """Each column is measured at its own lines, so without noise K, B, M are exact (1e-9); the other
    column, interpolated between the neighbouring lines, errs by |Z''| h^2 / 8 (1e-4 of |Z| here)."""
    fit = fit_frf(_rec(0, Noise(0.0, 0.0)))
    assert fit.spectrum == "lines" and fit.to_dict()["spectrum"] == "lines"
    for name, truth in (("K", K), ("B", B), ("M", M)):
        assert np.max(np.abs(getattr(fit, name) - truth)) < 1e-9 * np.abs(truth).max(), name
    excited = np.round(np.array(fit.metadata["protocol"]["frequencies_hz"]["x"]
                                + fit.metadata["protocol"]["frequencies_hz"]["y"]), 6)
    assert set(np.round(fit.frequencies_hz, 6)) <= set(excited)  # every frequency is an excited line
    rel = np.abs(fit.impedance - _true_z(fit.frequencies_hz)) / np.abs(_true_z(fit.frequencies_hz)).max()
    assert rel.max() < 3e-4
    assert np.all(fit.coherence > 0.999)


@pytest.fixture(scope="module")
def line_fits():
    return [fit_frf(_rec(seed)) for seed in range(30)]


def test_impedance_within_its_band_at_the_excited_lines(line_fits):
    """Issue 12: each element of Z within its 95 % band at >= 93 % of the excited frequencies (0.93-0.975
    over 30 records, every element; with half the variance, 0.78-0.81)."""
    inside = []
    for f in line_fits:
        _, hi = f.bands(0.05)
        inside.append(np.abs(f.impedance - _true_z(f.frequencies_hz)) <= hi - np.abs(f.impedance))
    per_element = np.concatenate(inside).mean(axis=0)
    assert np.all((0.93 <= per_element) & (per_element <= 0.975)), per_element


def test_parametric_standard_errors_are_calibrated(line_fits):
    """30 records: the standardised errors of K, B and M have RMS 0.85-1.2 and no bias (a variance half
    the right one gives 1.4; the 8-bin noise estimate gave 1.15-1.29 over 100 records)."""
    for name, truth in (("K", K), ("B", B), ("M", M)):
        z = np.array([(getattr(f, name) - truth) / getattr(f, f"{name}_se") for f in line_fits])
        rms = np.sqrt(np.mean(z**2))
        assert 0.85 <= rms <= 1.2, (name, rms)
        assert abs(z.mean()) < 0.25, (name, z.mean())


def test_lines_agree_with_the_dynamic_fit():
    """Issue 12: K, B and M from the frequency domain within 2 SE of the time-domain dynamic fit."""
    for seed in range(3):
        rec = _rec(seed)
        lines, dyn = fit_frf(rec), fit_dynamic(rec)
        for name in "KBM":
            gap = np.abs(getattr(lines, name) - getattr(dyn, name)) / getattr(lines, f"{name}_se")
            assert np.all(gap < 2.0), (seed, name, gap)


def test_coherence_follows_theory():
    """Issue 12: > 0.95 at 0.2 N, and falling with noise as theory says, S / (S + N sigma^2) at each line
    (S the noise-free force's power there, N the samples of the window): median difference < 0.02 at 0.2,
    1 and 3 N (no encoder noise)."""
    clean = fit_frf(_rec(4, Noise(0.0, 0.0)))
    means = []
    for sigma in (0.2, 1.0, 3.0):
        rec = _rec(4, Noise(sigma, 0.0))
        fit = fit_frf(rec)
        n = 30 * int(round(rec.rate))  # 3 periods of 10 s
        # the force at each line of the noise-free record: -Z D, from its exact Z and its displacement
        ref = LinearSubject(K=K, B=B, M=M, noise=Noise(0.0, 0.0)).simulate(multisine(seed=4), seed=104)
        hold = np.flatnonzero(ref.phase == "hold")[:n]
        F = np.fft.rfft(ref.force[hold] - ref.force[hold].mean(axis=0), axis=0)
        bins = np.round(fit.frequencies_hz * 30).astype(int)
        s = np.abs(F[bins]) ** 2
        theory = s / (s + n * sigma**2)
        assert np.median(np.abs(fit.coherence - theory)) < 0.02, sigma
        means.append(fit.coherence.mean())
    assert np.all(clean.coherence > 0.999)
    assert means[0] > 0.95 and means[0] > means[1] > means[2]


def test_welch_on_request_and_the_refusals():
    rec = _rec(0)
    assert fit_frf(rec, spectrum="welch").spectrum == "welch"
    with pytest.raises(DesignError, match="spectrum lines needs a multisine"):
        fit_frf(LinearSubject(K=K, B=B, M=M).simulate(stochastic(0.002, 10.0, 30.0, seed=1)), spectrum="lines")
    with pytest.raises(DesignError, match="'spectrum' parameter"):
        fit_frf(rec, spectrum="fft")
    one_period = LinearSubject(K=K, B=B, M=M).simulate(multisine(periods=1, seed=1))
    with pytest.raises(RecordingError, match="1 whole period"):
        fit_frf(one_period, spectrum="lines")
    assert fit_frf(one_period, segment=2.0).spectrum == "welch"  # 'auto' falls back

"""The frf's K, B, M over seeded repeats from the independent generator of `tests/ident/spectra.py` (issue 30,
item 4: a review had Bxx's z RMS at 1.46 over 16 records at 1 N). 60 records of 60 s on the package's
stochastic() and on the 4th-order Butterworth spectrum, at 0.2 N and at 1 N of white force noise, with the
command as instrument (the default).

Measured, with the window's leakage modelled exactly and each bin's weight independent of its own error: K and
M means within +/- 0.18, pooled RMS 0.96-1.10; B's means within 0.19, pooled RMS 0.96-1.05 and its intervals
cover 0.92-1.00 per entry (0.94-0.97 pooled). The review's 1.46 is not confirmed. On the generator's first noise stream one
Butterworth record in 60 had Byx 8.8 SE off: 0.16 N s/m of it was leakage, there without noise, which the
first-order smoothing correction left (a rough input spectrum); it is now 4.5 SE, a t(12) tail.
"""

import numpy as np
import pytest
from scipy import stats

from ident import fit_frf

from .spectra import B, K, M, record

RECORDS = 60


@pytest.mark.parametrize("force_rms", [0.2, 1.0])
@pytest.mark.parametrize("spectrum", ["stochastic", "butterworth"])
def test_frf_k_b_m_are_calibrated_at_two_noise_levels(spectrum, force_rms):
    fits = [fit_frf(record(spectrum, seed, duration=60.0, force_rms=force_rms)) for seed in range(RECORDS)]
    for name, truth in (("K", K), ("M", M)):
        z = np.array([(getattr(f, name) - truth) / getattr(f, f"{name}_se") for f in fits])
        assert np.all(np.abs(z.mean(axis=0)) <= 0.4), (force_rms, name, z.mean(axis=0))
        assert 0.85 <= np.sqrt(np.mean(z**2)) <= 1.15, (force_rms, name, np.sqrt(np.mean(z**2)))
    _check_b(fits, B, force_rms)


def _check_b(fits, truth, label):
    """B's standardised errors: means within +/- 0.4, RMS 0.85-1.15 (as K's and M's), and its t intervals at
    `B_df` cover 0.86-1.0 per entry and 0.92-0.98 pooled."""
    z = np.array([(f.B - truth) / f.B_se for f in fits])
    assert np.all(np.abs(z.mean(axis=0)) <= 0.4), (label, z.mean(axis=0))
    assert 0.85 <= np.sqrt(np.mean(z**2)) <= 1.15, (label, np.sqrt(np.mean(z**2)))
    q = np.array([stats.t.ppf(0.975, f.B_df) for f in fits])[:, None, None]
    cover = np.mean(np.abs(z) <= q, axis=0)
    assert np.all((0.86 <= cover) & (cover <= 1.0)) and 0.92 <= cover.mean() <= 0.98, (label, cover)


@pytest.mark.parametrize("spectrum", ["stochastic", "butterworth"])
def test_frf_is_calibrated_for_a_joint(spectrum):
    """One coordinate (the generator's first axis), 100 records of 60 s at 1 N. B's SE scaled by its imaginary
    parts' residual variance (n_b - 1 = 12 df), as it was, covered 0.910-0.925 on the review's own 1-D generator;
    from the weights alone, with weights independent of each bin's error, 0.943 (400 records)."""
    fits = [fit_frf(record(spectrum, seed, duration=60.0, force_rms=1.0, dof=1)) for seed in range(100)]
    for name, truth in (("K", K[:1, :1]), ("M", M[:1, :1])):
        z = np.array([(getattr(f, name) - truth) / getattr(f, f"{name}_se") for f in fits])
        assert abs(z.mean()) <= 0.3 and 0.85 <= np.sqrt(np.mean(z**2)) <= 1.15, (spectrum, name, z.mean())
    _check_b(fits, B[:1, :1], spectrum)


def test_a_rough_input_spectrum_leaks_nothing_into_k_b_m():
    """Without noise, on the Butterworth spectrum (Gaussian coefficients: a rough realised spectrum), K, B, M come
    back within 1e-5 of their largest entry (measured 0.8-2.0e-6). The first-order smoothing correction before
    left K 2.6 N/m off on the first record, and B up to 0.24 N s/m (3 %) on the generator's first noise stream."""
    for seed in range(5):
        fit = fit_frf(record("butterworth", seed, duration=60.0, force_rms=0.0, position_rms=0.0))
        for name, truth in (("K", K), ("B", B), ("M", M)):
            assert np.abs(getattr(fit, name) - truth).max() < 1e-5 * np.abs(truth).max(), (seed, name)

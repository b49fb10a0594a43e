"""The frf's K, B, M over seeded repeats from the independent generator of `tests/ident/spectra.py` (issue 30,
item 4: a review had Bxx's z RMS at 1.46 over 16 records at 1 N). 60 records of 60 s on the package's
stochastic() and on the 4th-order Butterworth spectrum, at 0.2 N and at 1 N of white force noise, with the
command as instrument (the default).

Measured, with the window's leakage modelled exactly: K and M means within +/- 0.18, pooled RMS 0.97-1.11; B's
means within 0.27, pooled RMS 1.05-1.16 (B's SE has n_b - 1 = 12 df, whose t has RMS 1.10) and its t intervals
cover 0.90-1.00 per entry. The review's 1.46 is not confirmed. On the generator's first noise stream one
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
    z = np.array([(f.B - B) / f.B_se for f in fits])
    assert np.all(np.abs(z.mean(axis=0)) <= 0.4), (force_rms, z.mean(axis=0))
    # t(12) has RMS 1.10: a normal-based SE without the t would show 1.10 too, so the intervals are tested at t
    assert 0.9 <= np.sqrt(np.mean(z**2)) <= 1.3, (force_rms, np.sqrt(np.mean(z**2)))
    q = np.array([stats.t.ppf(0.975, f.B_df) for f in fits])[:, None, None]
    cover = np.mean(np.abs(z) <= q, axis=0)
    assert np.all((0.86 <= cover) & (cover <= 1.0)) and 0.92 <= cover.mean() <= 0.98, (force_rms, cover)


def test_a_rough_input_spectrum_leaks_nothing_into_k_b_m():
    """Without noise, on the Butterworth spectrum (Gaussian coefficients: a rough realised spectrum), K, B, M come
    back within 1e-5 of their largest entry (measured 0.8-2.0e-6). The first-order smoothing correction before
    left K 2.6 N/m off on the first record, and B up to 0.24 N s/m (3 %) on the generator's first noise stream."""
    for seed in range(5):
        fit = fit_frf(record("butterworth", seed, duration=60.0, force_rms=0.0, position_rms=0.0))
        for name, truth in (("K", K), ("B", B), ("M", M)):
            assert np.abs(getattr(fit, name) - truth).max() < 1e-5 * np.abs(truth).max(), (seed, name)

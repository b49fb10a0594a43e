"""The cascade under 5 Hz coloured force noise (issue 27, item 4), in a module of its own so that the suite's
workers can run it beside test_cascade.py's group (tests/ident/cascade_cases.py's recordings)."""

import numpy as np
import pytest
from scipy import stats

from ident import fit_cascade
from tests.ident.cascade_cases import KI, KR, cascade_recording


def _z(fit):
    return np.r_[((fit.matrix("K_i") - KI) / fit.matrix_se("K_i")).ravel(),
                 ((fit.matrix("K_r") - KR) / fit.matrix_se("K_r")).ravel()]


@pytest.mark.filterwarnings("ignore:.*poorly separated:protocols.errors.DataWarning")  # honest here: a weak split
def test_calibrated_with_the_delay_given():
    """The delay given, 40 records of 20 s: each K_i and K_r entry's z RMS within [0.7, 1.35] (an RMS of 40
    z's has SD about 0.11; 1.05-1.12 measured over 150 records). An iid covariance is 2-4 times too small."""
    z = np.array([_z(fit_cascade(cascade_recording(seed, duration=20.0, force_rms=0.4, noise_bandwidth=5.0),
                                 delay=0.030)) for seed in range(40)])
    rms = np.sqrt(np.mean(z**2, axis=0))
    assert rms.min() > 0.7 and rms.max() < 1.35, rms


@pytest.mark.filterwarnings("ignore:.*poorly separated:protocols.errors.DataWarning")  # honest here: a weak split
def test_calibrated_with_the_delay_estimated():
    """5 Hz coloured force noise (0.4 N), 100 records of 20 s, every K_i and K_r entry (issue 27, item 4): the
    prewhitened second pass (feasible GLS, the default here: the noise is low-frequency).

    The delay estimated (both terms fitted, the truth's): the z RMS of all entries together within [0.9, 1.15]
    (0.92 here, 1.04 on seeds 100-199), each entry's within [0.75, 1.25] (0.77-1.04 here, 0.92-1.15 on seeds 100-199: the entries' z's move
    together, so 100 records pin the pooled RMS better than any entry's), each mean within +/- 0.3 (a mean of
    100 z's has SD 0.1; measured within 0.11). Without the second pass the means reached 0.36 on these
    records, and over 400 records one delay 25 ms off put coefficients 77 SE off (docs/methods.md). An iid
    covariance gives entries' z RMS of 1.8-2.2 here, the delay's uncertainty left out a pooled RMS of 1.6. The
    delay's own interval is checked too: z RMS within [0.75, 1.3]."""
    free, zd = [], []
    for seed in range(100):
        fit = fit_cascade(cascade_recording(seed, duration=20.0, force_rms=0.4, noise_bandwidth=5.0),
                          reflex_terms="both")
        assert "GLS" in fit.cov_type
        free.append(_z(fit))
        zd.append((fit.delay - 0.030) / ((fit.delay_ci[1] - fit.delay_ci[0]) / 2 / stats.t.ppf(0.975, fit.df)))
    free = np.array(free)
    # the delay's interval: its half-width over the t quantile is the delay's SE (z RMS 0.97 over 200 records)
    assert 0.75 < np.sqrt(np.mean(np.square(zd))) < 1.3, np.sqrt(np.mean(np.square(zd)))
    rms = np.sqrt(np.mean(free**2, axis=0))
    assert 0.9 < np.sqrt(np.mean(free**2)) < 1.15 and rms.min() > 0.75 and rms.max() < 1.25, rms
    assert np.abs(free.mean(axis=0)).max() < 0.3, free.mean(axis=0)

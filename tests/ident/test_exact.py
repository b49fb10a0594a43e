"""The exact reference of the CR2 t statistic (`ident.exact`): its tail against scipy's t and noncentral t, and
its critical values and power against brute-force Monte Carlo of the statistic itself (cr2_cov under a fixed
working model), where Bell-McCaffrey's t is measurably off."""

import numpy as np
import pytest
from scipy import stats

from ident.exact import ExactReference, ratio_tail, ratio_tails
from ident.robust import bm_df, cr2_cov

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("exact")

CURL = np.array([0.0, -1.0, 1.0, 0.0])
K = np.array([[320.0, -45.0], [-45.0, 210.0]])


@pytest.mark.parametrize("nu", [1, 2, 5, 40, 400])
def test_ratio_tail_is_the_t_tail(nu):
    """z / sqrt(chi2_nu / nu) is t_nu: P(|T| > q) from the characteristic function within 1e-6 of scipy's, from
    the centre to the far tail (q = 6 at nu = 40 is a probability of 5e-7)."""
    g = np.r_[0.0, np.full(nu, 1.0 / nu)]
    a = np.r_[1.0, np.zeros(nu)]
    for q in (0.3, 1.0, 2.0, 3.0, 6.0):
        assert ratio_tail(g, a, q) == pytest.approx(2 * stats.t.sf(q, nu), abs=1e-6)


@pytest.mark.parametrize("nu", [2, 10, 200])
def test_critical_value_and_power_are_t_and_noncentral_t(nu):
    ref = ExactReference.from_forms([(np.r_[0.0, np.full(nu, 1.0 / nu)], np.r_[1.0, np.zeros(nu)])])
    assert ref.critical(0, 0.05) == pytest.approx(stats.t.isf(0.025, nu), rel=1e-5)
    assert ref.critical(0, 0.01) == pytest.approx(stats.t.isf(0.005, nu), rel=1e-5)
    for delta in (0.0, 1.0, 3.0):
        q = stats.t.isf(0.025, nu)
        expected = stats.nct.sf(q, nu, delta) + stats.nct.cdf(-q, nu, delta)
        assert ref.power(0, delta) == pytest.approx(expected, abs=0.005)


def _gain_dominated(n_rep=1):
    """8 directions, 8 mm: epoch covariances of small noise plus stiffness CV 0.1 along K d_i."""
    ang = np.radians(np.arange(0, 360, 45.0))
    d = 0.008 * np.tile(np.column_stack([np.cos(ang), np.sin(ang)]), (n_rep, 1))
    g = d @ K.T
    omega = 4e-5 * np.eye(2) + 0.1**2 * np.einsum("ir,is->irs", g, g)
    return d, omega


def _statistics(d, omega, reps, seed, delta=0.0):
    """The CR2 t of the curl over `reps` draws of the epoch errors, vectorised; the first few are checked
    against `cr2_cov`, the estimator's own code."""
    from ident.robust import _adjustments

    rng = np.random.default_rng(seed)
    n = d.shape[0]
    root = np.linalg.cholesky(omega)
    c = np.linalg.inv(d.T @ d)
    k_true = K + np.array([[0.0, -delta / 2], [delta / 2, 0.0]])
    eps = np.einsum("irs,nis->nir", root, rng.standard_normal((reps, n, 2)))
    f = -(d @ k_true.T)[None] + eps
    k_hat = -np.einsum("ab,ib,nir->nra", c, d, f)  # (reps, row, col)
    resid = f + np.einsum("ia,nra->nir", d, k_hat)
    resid_maker, adj = _adjustments(d, c, omega)
    w = (np.kron(np.eye(2), c) @ CURL).reshape(2, 2)  # [force row, displacement column]
    var = np.sum(np.einsum("irs,nis,rt,it->ni", adj, resid, w, d) ** 2, axis=1)
    ts = (k_hat[:, 1, 0] - k_hat[:, 0, 1]) / np.sqrt(var)
    for r in range(3):
        cov = cr2_cov(d, resid[r], None, omega)
        assert ts[r] == pytest.approx((k_hat[r, 1, 0] - k_hat[r, 0, 1]) / np.sqrt(CURL @ cov @ CURL), rel=1e-9)
    return ts


@pytest.fixture(scope="module")
def null_draws():
    d, omega = _gain_dominated()
    return d, omega, _statistics(d, omega, 20_000, seed=3)


def test_exact_critical_value_holds_the_level_where_bell_mccaffrey_does_not(null_draws):
    """Gain-dominated 8 epochs, the working model known: the exact 5 % critical value rejects 0.05 +/- 0.005
    (3.2 binomial SD at 20000 draws). Bell-McCaffrey's t at the Satterthwaite df rejects about 0.02 here, and a
    normal reference 0.10: both outside. The p-value is the tail at the observed |T| (its mean rejection)."""
    d, omega, ts = null_draws
    ref = ExactReference(d, CURL, omega)
    q = ref.critical(0, 0.05)
    assert np.mean(np.abs(ts) > q) == pytest.approx(0.05, abs=0.005)
    q_bm = stats.t.isf(0.025, bm_df(d, CURL, omega))
    assert abs(np.mean(np.abs(ts) > q_bm) - 0.05) > 0.01  # the reference this replaces is measurably off
    p = np.array([ref.sf(0, t) for t in ts[:2000]])
    assert np.mean(p < 0.05) == pytest.approx(np.mean(np.abs(ts[:2000]) > q), abs=1e-9)
    assert np.mean(p < 0.2) == pytest.approx(0.2, abs=0.027)  # 3 SD at 2000: the whole null distribution


def test_a_fit_with_its_reference_pickles():
    """Batches send fits between processes."""
    import pickle

    d, omega = _gain_dominated()
    ref = ExactReference(d, CURL, omega)
    q = ref.critical(0)
    back = pickle.loads(pickle.dumps(ref))
    assert back.critical(0) == q and back.sf(0, 2.0) == ref.sf(0, 2.0)


def test_exact_power_is_the_rejection_rate_of_the_statistic():
    d, omega = _gain_dominated()
    ref = ExactReference(d, CURL, omega)
    sd = np.sqrt(CURL @ np.kron(np.eye(2), np.linalg.inv(d.T @ d)) @ _meat(d, omega)
                 @ np.kron(np.eye(2), np.linalg.inv(d.T @ d)) @ CURL)
    for delta in (2.0 * sd, 4.0 * sd):
        ts = _statistics(d, omega, 20_000, seed=11, delta=delta)
        q = ref.critical(0, 0.05)
        # 3 binomial SD at 20000 draws is about 0.011 at 0.5
        assert ref.power(0, delta) == pytest.approx(np.mean(np.abs(ts) > q), abs=0.011)


def _meat(d, omega):
    return sum(np.kron(o, np.outer(di, di)) for di, o in zip(d, omega))


def test_the_batched_tails_and_critical_values_are_the_scalar_ones():
    """Issue 28, item 4: `ratio_tails` on zero-padded forms in one array equals each form evaluated alone (no
    padding) to 1e-14, and `critical_many` (the secant of all contrasts in lockstep) the scalar secant's critical
    values to 1e-12, on forms of 3-40 terms (the batch padded with g = 1 instead of 0 fails it; `ratio_tail`, the
    one-form case, is checked against t's tail above, and the a_k taken unsquared fails the level test)."""
    rng = np.random.default_rng(7)
    forms = []
    for _ in range(40):
        k = int(rng.integers(3, 40))
        forms.append((np.append(rng.gamma(rng.uniform(0.3, 3.0), 1.0, k - 1), 0.0), rng.standard_normal(k)))
    width = max(g.size for g, _ in forms)
    g = np.array([np.pad(f[0], (0, width - f[0].size)) for f in forms])
    a = np.array([np.pad(f[1], (0, width - f[1].size)) for f in forms])
    q = rng.uniform(0.5, 6.0, len(forms))
    scalar = np.array([ratio_tail(gi, ai, qi) for (gi, ai), qi in zip(forms, q)])
    np.testing.assert_allclose(ratio_tails(g, a, q), scalar, rtol=0, atol=1e-14)
    ref = ExactReference.from_forms(forms)
    batch = ref.critical_many(range(len(forms)), 0.05)
    alone = np.array([ExactReference.from_forms(forms)._critical_uncached(j, 0.05) for j in range(len(forms))])
    np.testing.assert_allclose(batch, alone, rtol=1e-12)

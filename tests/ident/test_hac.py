import numpy as np

import pytest

from ident import default_lags, newey_west, newey_west_direct
from ident.hac import conditional_hac


def test_moving_sum_form_equals_the_lag_sum_up_to_the_edges():
    rng = np.random.default_rng(3)
    n = 20_000
    x = np.column_stack([np.ones(n), rng.standard_normal((n, 3))])
    e = np.zeros((n, 2))
    for k in range(1, n):  # AR(1) residuals: coloured, as in the dynamic fit
        e[k] = 0.8 * e[k - 1] + rng.standard_normal(2)
    fast, lags = newey_west(x, e, 12)
    slow, _ = newey_west_direct(x, e, 12)
    assert lags == 12
    # the L windows that run off the ends are left out: differences of order L/n of the diagonal scale
    scale = np.sqrt(np.outer(np.diag(slow), np.diag(slow)))
    assert np.max(np.abs(fast - slow) / scale) < 10 * 12 / n


def test_hac_is_wider_than_iid_for_coloured_residuals():
    rng = np.random.default_rng(4)
    n = 20_000
    x = np.column_stack([np.ones(n), rng.standard_normal(n)])
    x[:, 1] = np.convolve(x[:, 1], np.ones(20) / 20, mode="same")  # slow regressor
    e = np.convolve(rng.standard_normal(n), np.ones(20) / 20, mode="same")[:, None]
    hac, _ = newey_west(x, e, 60)
    iid = np.linalg.inv(x.T @ x) * (e**2).mean()
    assert hac[1, 1] > 5 * iid[1, 1]
    assert default_lags(100) == 4


def test_conditional_hac_is_the_covariance_of_the_scores_given_the_instruments():
    """Fixed band-limited instruments, AR(1) noise (rho 0.9, rows correlated 0.5) drawn 300 times: the
    covariance of sum_t e_t (x) z_t over the draws equals the exact sum_l Gamma(l) (x) C_z(l), and the
    estimator's mean is within 8 % of it on the diagonal (lags 0 alone, an iid covariance: a fifth)."""
    from ident.hac import conditional_hac

    rng = np.random.default_rng(5)
    n, rho = 1500, 0.9
    raw = rng.standard_normal((n + 200, 2))
    kernel = np.hanning(15) / np.hanning(15).sum()
    z = np.column_stack([np.ones(n)] + [np.convolve(raw[:, j], kernel, mode="same")[100:-100] for j in range(2)])
    chol = np.linalg.cholesky(np.array([[1.0, 0.5], [0.5, 1.0]]))
    gamma0 = chol @ chol.T / (1 - rho**2)
    exact = np.kron(gamma0, z.T @ z)
    for lag in range(1, 200):
        block = np.kron(rho**lag * gamma0, z[lag:].T @ z[:-lag])
        exact += block + block.T
    sums, est, iid = [], [], []
    for _ in range(300):
        w = rng.standard_normal((n + 100, 2)) @ chol.T
        e = np.zeros_like(w)
        for t in range(1, w.shape[0]):
            e[t] = rho * e[t - 1] + w[t]
        e = e[100:]
        sums.append((e[:, :, None] * z[:, None, :]).reshape(n, -1).sum(axis=0))
        est.append(conditional_hac(z, e).meat)
        iid.append(conditional_hac(z, e, max_lag=0).meat)
    emp = np.cov(np.array(sums).T)
    d = np.sqrt(np.diag(exact))
    assert np.max(np.abs(emp - exact) / np.outer(d, d)) < 0.2  # 300 draws: the exact formula holds
    ratio = np.diag(np.mean(est, axis=0)) / np.diag(exact)
    assert np.all((0.92 <= ratio) & (ratio <= 1.08)), ratio
    assert np.all(np.diag(np.mean(iid, axis=0)) / np.diag(exact) < 0.3)


@pytest.mark.parametrize("k, q, max_lag", [(1, 5, None), (2, 14, None), (3, 12, 7), (2, 8, 0)])
def test_conditional_hac_per_equation_instruments_is_the_sum_over_lags(k, q, max_lag):
    """The (n, k, q) form (computed by FFT convolution) equals sum_l sum_(r, r') Gamma_e(l)[r, r'] sum_t
    z_t,r z_(t-l),r'^T written out, at the bandwidth it chose, to 1e-12 (clipped and scaled alike)."""
    rng = np.random.default_rng(k * 100 + q)
    n = 1500
    e = rng.normal(size=(n, k))
    for j in range(k):
        e[:, j] = np.convolve(e[:, j], np.ones(4 + 3 * j), "same")  # coloured, differently per row
    z = np.cumsum(rng.normal(size=(n, k, q)), axis=0) * 0.05 + rng.normal(size=(n, k, q))
    got = conditional_hac(z, e, max_lag)
    lags = int(got.bandwidth)
    meat = sum(e[:, r] @ e[:, r2] / n * (z[:, r].T @ z[:, r2]) for r in range(k) for r2 in range(k))
    for lag in range(1, lags + 1):
        g = e[lag:].T @ e[:-lag] / n
        block = sum(g[r, r2] * (z[lag:, r].T @ z[:-lag, r2]) for r in range(k) for r2 in range(k))
        meat = meat + block + block.T
    lam, vec = np.linalg.eigh(meat)
    meat = (vec * np.clip(lam, 0.0, None)) @ vec.T * (n / (n - q // k))
    assert np.abs(got.meat - meat).max() <= 1e-12 * np.abs(meat).max()


@pytest.mark.parametrize("k, p, max_lag", [(1, 6, 90), (3, 5, 120), (2, 9, 70)])
def test_conditional_hac_plain_form_past_the_fft_lags_is_the_sum_over_lags(k, p, max_lag):
    """The (n, p) form beyond FFT_LAGS (each pair of equations its own FFT convolution of the instruments)
    equals sum_l Gamma_e(l) (x) sum_t z_t z_(t-l)^T and its transposes written out, to 1e-12."""
    rng = np.random.default_rng(k * 10 + p)
    n = 1200
    e = rng.normal(size=(n, k)) @ rng.normal(size=(k, k))
    z = np.cumsum(rng.normal(size=(n, p)), axis=0) * 0.05 + rng.normal(size=(n, p))
    got = conditional_hac(z, e, max_lag)
    assert int(got.bandwidth) == max_lag
    meat = np.kron(e.T @ e / n, z.T @ z)
    for lag in range(1, max_lag + 1):
        block = np.kron(e[lag:].T @ e[:-lag] / n, z[lag:].T @ z[:-lag])
        meat = meat + block + block.T
    lam, vec = np.linalg.eigh(meat)
    meat = (vec * np.clip(lam, 0.0, None)) @ vec.T * (n / (n - p))
    assert np.abs(got.meat - meat).max() <= 1e-12 * np.abs(meat).max()


@pytest.mark.parametrize("phi", [(0.6, 0.3), (0.0, 0.5)])
def test_conditional_hac_df_is_bartletts_from_statsmodels_autocorrelations(phi):
    """The df the dynamic fit's t takes: n / (1 + 2 sum_(l <= L) rho_l^2) - p, the smaller of the equations', at the
    lags L the HAC chose, with rho from statsmodels' acf (an independent computation). AR(1) residuals of
    coefficients `phi` keep it above n / 4, where no spectral line is looked for. A normal reference in place
    of the t (df = inf) or a df without the - p fails this."""
    from statsmodels.tsa.stattools import acf

    rng = np.random.default_rng(11)
    n, p = 4000, 7
    e = np.zeros((n, 2))
    shocks = rng.standard_normal((n, 2))
    for t in range(1, n):
        e[t] = np.asarray(phi) * e[t - 1] + shocks[t]
    e -= e.mean(axis=0)  # acf removes the mean; the fit's residuals have it removed by the intercept
    z = np.column_stack([np.ones(n), rng.standard_normal((n, p - 1))])
    hac = conditional_hac(z, e)
    lags = int(hac.bandwidth)
    assert lags >= 10
    expected = min(n / (1.0 + 2.0 * np.sum(acf(e[:, r], nlags=lags, fft=True)[1:] ** 2)) for r in range(2)) - p
    assert hac.lines == 0
    assert hac.df == pytest.approx(expected, rel=1e-9)

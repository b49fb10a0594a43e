import numpy as np

from ident import default_lags, newey_west, newey_west_direct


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

"""Heteroskedasticity- and autocorrelation-consistent covariance (Newey & West 1987).

For the multivariate regression Y = X Theta + E (Y and E n x k, X n x p), the
scores are g_t = e_t (x) x_t and

    Cov(vec Theta) = (I_k (x) A) S (I_k (x) A),  A = (X^T X)^-1,
    S = sum_{l=-L..L} w_l Gamma_l,  Gamma_l = sum_t g_t g_{t-l}^T,  w_l = 1 - |l| / (L + 1)

(Bartlett weights, so S is positive semi-definite). vec Theta stacks the
columns of Theta (equation by equation). The default lag is Newey and West's
(1994) rule L = floor(4 (n / 100)^(2/9)).

`newey_west` computes S in one pass from moving sums of the scores,
S = sum_t G_t G_t^T / (L + 1) with G_t = g_t + ... + g_{t+L}: the Bartlett
kernel exactly, except that the L windows running off the end of the series
are left out (a relative difference of order L / n). `newey_west_direct`
sums the lagged products; the two are tested against each other.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["newey_west", "newey_west_direct", "default_lags"]


def default_lags(n: int) -> int:
    """Newey-West (1994) rule of thumb, floor(4 (n/100)^(2/9))."""
    return int(np.floor(4.0 * (n / 100.0) ** (2.0 / 9.0)))


def _scores(x, e):
    n, p = x.shape
    return (e[:, :, None] * x[:, None, :]).reshape(n, e.shape[1] * p)


def newey_west(x: NDArray[np.float64], e: NDArray[np.float64], lags: int | None = None
               ) -> tuple[NDArray[np.float64], int]:
    """HAC covariance of vec Theta (equation-major) and the lag used, from moving sums of the scores."""
    n, p = x.shape
    k = e.shape[1]
    lags = default_lags(n) if lags is None else int(lags)
    gt = (e.T[:, None, :] * x.T[None, :, :]).reshape(k * p, n)  # scores as rows: cumsum runs along memory
    c = np.zeros((k * p, n + 1))
    np.cumsum(gt, axis=1, out=c[:, 1:])
    w = min(lags, n - 1) + 1
    moving = c[:, w:] - c[:, :-w]  # G_t = g_t + ... + g_{t+L}
    s = moving @ moving.T / w
    a = np.linalg.inv(x.T @ x)
    bread = np.kron(np.eye(k), a)
    return bread @ s @ bread, lags


def newey_west_direct(x: NDArray[np.float64], e: NDArray[np.float64], lags: int | None = None
                      ) -> tuple[NDArray[np.float64], int]:
    """The textbook sum over lags (slower; the reference for `newey_west`)."""
    n, p = x.shape
    k = e.shape[1]
    lags = default_lags(n) if lags is None else int(lags)
    g = _scores(x, e)  # score of equation j, regressor i at j * p + i
    s = g.T @ g
    for lag in range(1, min(lags, n - 1) + 1):
        gamma = g[lag:].T @ g[:-lag]
        s += (1.0 - lag / (lags + 1.0)) * (gamma + gamma.T)
    a = np.linalg.inv(x.T @ x)
    bread = np.kron(np.eye(k), a)
    return bread @ s @ bread, lags

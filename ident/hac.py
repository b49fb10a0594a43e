"""Heteroskedasticity- and autocorrelation-consistent covariance (Newey & West 1987).

For the multivariate regression Y = X Theta + E (Y and E n x k, X n x p), the
scores are g_t = e_t (x) x_t and

    Cov(vec Theta) = (I_k (x) A) S (I_k (x) A),  A = (X^T X)^-1,
    S = sum_{l=-L..L} w_l Gamma_l,  Gamma_l = sum_t g_t g_{t-l}^T,  w_l = 1 - |l| / (L + 1)

(Bartlett weights, so S is positive semi-definite). vec Theta stacks the
columns of Theta (equation by equation). The default lag is Newey and West's
(1994) rule L = floor(4 (n / 100)^(2/9)).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["newey_west", "default_lags"]


def default_lags(n: int) -> int:
    """Newey-West (1994) rule of thumb, floor(4 (n/100)^(2/9))."""
    return int(np.floor(4.0 * (n / 100.0) ** (2.0 / 9.0)))


def newey_west(x: NDArray[np.float64], e: NDArray[np.float64], lags: int | None = None
               ) -> tuple[NDArray[np.float64], int]:
    """HAC covariance of vec Theta (equation-major) and the lag used."""
    n, p = x.shape
    k = e.shape[1]
    lags = default_lags(n) if lags is None else int(lags)
    g = (e[:, :, None] * x[:, None, :]).reshape(n, k * p)  # score of equation j, regressor i at j * p + i
    s = g.T @ g
    for lag in range(1, min(lags, n - 1) + 1):
        gamma = g[lag:].T @ g[:-lag]
        s += (1.0 - lag / (lags + 1.0)) * (gamma + gamma.T)
    a = np.linalg.inv(x.T @ x)
    bread = np.kron(np.eye(k), a)
    return bread @ s @ bread, lags

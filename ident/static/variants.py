"""Variants of the static (epoch-mean) fit beyond ordinary least squares.

All work on the epoch means d_i (m) and f_i (N) of `ident.static` (d coordinates each) and return
K (d x d, N/m) and the covariance of vec K (row-major: Kxx, Kxy, Kyx, Kyy in the plane).

- `fit_pd`: least squares weighted by the residual covariance Sigma-hat of the
  unconstrained fit, subject to Ks positive semi-definite (cvxpy + Clarabel).
  When the unconstrained estimate is already spring-like the two agree. The
  covariance reported is the unconstrained one.
- `fit_tls`: total least squares, for when the displacement means are noisy
  too: the columns of [D, F] are scaled by the noise level of each epoch mean
  (white-noise level of the samples from their first differences, times
  sqrt(1/n_hold + 1/n_baseline)), then K comes from the SVD of the scaled
  matrix. Covariance by epoch bootstrap: resamples whose displacements do
  not identify K (all on one line, condition number above
  `ident.static.limits.COND_RANK`) are left out and counted (a DataWarning above
  5 %). The curl test takes the Bell-McCaffrey df of the least-squares fit
  (sizes 0.04-0.05 at 8-24 epochs; scaling the bootstrap variance by
  n / (n - 2), as HC1 does, made it conservative, 0.02 at 8 epochs).
- `fit_huber`: a multivariate Huber M-estimator by iteratively reweighted least
  squares: each epoch's weight is min(1, c / r_i), r_i its residual's
  Mahalanobis length under the current Sigma, c = 1.345 * sqrt(d) (d = 2: `HUBER_C`); Sigma is
  re-estimated from the weighted residuals. It down-weights epochs where the
  subject pushed voluntarily. Covariance (in `ident.static`): at the final
  weights, treated as fixed, the weighted CR2 sandwich (robust) or
  Sigma_w (x) (D^T W D)^-1 (classical).
- `bootstrap_ls`: the epoch bootstrap of the least-squares K, vectorised.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["fit_pd", "fit_tls", "fit_huber", "bootstrap_ls", "HUBER_C"]

HUBER_C = 1.345 * np.sqrt(2.0)


def fit_pd(d: NDArray, f: NDArray, sigma: NDArray) -> NDArray:
    """K minimising the Sigma-weighted residuals with (K + K^T)/2 >= 0."""
    import cvxpy as cp

    w = np.linalg.cholesky(np.linalg.inv(sigma))  # w w^T = Sigma^-1, so ||r w||^2 is the Mahalanobis norm
    dof = d.shape[1]
    K = cp.Variable((dof, dof))
    prob = cp.Problem(cp.Minimize(cp.sum_squares((f + d @ K.T) @ w)), [(K + K.T) / 2 >> 0])
    prob.solve(solver=cp.CLARABEL)
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise ValueError(f"positive-definite fit did not solve (status {prob.status})")
    return np.asarray(K.value)


def _tls(d: NDArray, f: NDArray, sd_d: NDArray, sd_f: NDArray) -> NDArray:
    return _tls_batch(d[None], f[None], sd_d, sd_f)[0]


def _tls_batch(d: NDArray, f: NDArray, sd_d: NDArray, sd_f: NDArray) -> NDArray:
    """Total least squares K (module docstring) of a stack of epoch sets d, f (b, n, dof): (b, dof, dof)."""
    dof = d.shape[-1]
    c = np.concatenate([d / sd_d, -f / sd_f], axis=-1)
    v = np.swapaxes(np.linalg.svd(c, full_matrices=False)[2], -1, -2)
    x = -v[:, :dof, dof:] @ np.linalg.inv(v[:, dof:, dof:])
    return np.swapaxes(x * (1.0 / sd_d)[:, None] * sd_f[None, :], -1, -2)


def fit_tls(d: NDArray, f: NDArray, sd_d: NDArray, sd_f: NDArray, *, n_boot: int = 1000, seed: int = 0,
            source: str = "epochs"):
    """Total least squares K, its epoch-bootstrap covariance and the number of degenerate resamples left out."""
    import warnings

    from protocols.errors import DataWarning

    from .limits import COND_RANK

    k = _tls(d, f, sd_d, sd_f)
    n, dof = d.shape
    if n_boot < 2:
        return k, np.full((dof * dof, dof * dof), np.nan), 0
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, (n_boot, n))
    sv = np.linalg.svd(d[idx], compute_uv=False)  # all resamples at once (a loop of SVDs took 20 s per 200 fits)
    keep = sv[:, -1] * COND_RANK > sv[:, 0]
    try:
        boots = list(_tls_batch(d[idx[keep]], f[idx[keep]], sd_d, sd_f).reshape(-1, dof * dof))
        dropped = int(n_boot - keep.sum())
    except np.linalg.LinAlgError:  # a singular block in some resample: one at a time, that one left out
        boots, dropped = [], int(n_boot - keep.sum())
        for sel in idx[keep]:
            try:
                boots.append(_tls(d[sel], f[sel], sd_d, sd_f).ravel())
            except np.linalg.LinAlgError:
                dropped += 1
    if dropped > 0.05 * n_boot:
        warnings.warn(f"{source}: {dropped} of {n_boot} bootstrap resamples of the {n} epochs could not identify K "
                      "and were left out; the TLS standard errors rest on the rest", DataWarning, stacklevel=3)
    if len(boots) < 2:
        return k, np.full((dof * dof, dof * dof), np.nan), dropped
    return k, np.atleast_2d(np.cov(np.array(boots).T)), dropped  # 1x1 for a joint (np.cov gives a scalar)


def fit_huber(d: NDArray, f: NDArray, *, iterations: int = 50, tol: float = 1e-10):
    """Multivariate Huber estimate: (K, the weighted residual covariance Sigma_w, final epoch weights)."""
    n = d.shape[0]
    w = np.ones(n)
    k = None
    for _ in range(iterations):
        dw = d * w[:, None]
        kt = np.linalg.solve(d.T @ dw, dw.T @ -f)
        r = f + d @ kt
        sigma = (r * w[:, None]).T @ r / max(w.sum() - d.shape[1], 1.0)
        dist = np.sqrt(np.einsum("ij,jk,ik->i", r, np.linalg.inv(sigma), r))
        w_new = np.minimum(1.0, 1.345 * np.sqrt(d.shape[1]) / np.maximum(dist, 1e-300))
        done = k is not None and np.max(np.abs(kt.T - k)) <= tol * (1.0 + np.max(np.abs(k)))
        k, w = kt.T, w_new
        if done:
            break
    return k, sigma, w


def bootstrap_ls(d: NDArray, f: NDArray, n_boot: int, seed: int) -> NDArray:
    """Least-squares K of `n_boot` epoch resamples, shape (n_boot, d, d)."""
    rng = np.random.default_rng(seed)
    n = d.shape[0]
    idx = rng.integers(0, n, (n_boot, n))
    db, fb = d[idx], f[idx]
    gram = np.einsum("bni,bnj->bij", db, db)
    rhs = np.einsum("bni,bnj->bij", db, -fb)
    ok = np.linalg.det(gram) > 1e-12 * np.einsum("bii->b", gram) ** 2
    kt = np.linalg.solve(gram[ok], rhs[ok])
    return np.transpose(kt, (0, 2, 1))

"""Small-sample corrected sandwich covariance over epochs (CR2) and Bell-McCaffrey degrees of freedom.

The static fit is the multivariate regression f_i = -K d_i + e_i over epochs
i = 1..n, both force rows on the same design D (n x 2), optionally with fixed
epoch weights w_i (the Huber variant's final weights). With
D~ = W^1/2 D, C = (D~^T D~)^-1 and the hat matrix P = D~ C D~^T (n x n), an
epoch's two observations have the leverage matrix h_i I_2, h_i = P_ii, so the
bias-reduced linearisation of Bell & McCaffrey (2002) (CR2; Pustejovsky &
Tipton 2018) scales each epoch's residual by (1 - h_i)^-1/2:

    Cov(vec K) = (I_2 (x) C) [sum_i w_i^2 e_i e_i^T / (1 - h_i) (x) d_i d_i^T] (I_2 (x) C),

vec K = (Kxx, Kxy, Kyx, Kyy). It is exactly unbiased when the epochs share one
residual covariance Sigma, and stays consistent when they do not: trial-to-
trial variability of the stiffness makes epoch i's residual covariance
Sigma + cv^2 (K d_i)(K d_i)^T, which the classical Sigma-hat (x) (D^T D)^-1
misattributes (3-4 times too large a curl SE at cv 0.03-0.1).

Degrees of freedom of a contrast c^T vec K (Bell & McCaffrey 2002; Imbens &
Kolesar 2016): the CR2 variance is e^T G G^T e with G's column i equal to
(I - P) restricted to epoch i's rows times a_i = (1 - h_i)^-1/2 u_i,
u_i,r = w_i^1/2 d_i^T C c_r (c_r: c's entries on force row r). Under a working
model in which epoch j's residual has covariance Omega_j, the n x n matrix
M_ik = sum_j (I - P)_ij (I - P)_kj a_i^T Omega_j a_k gives the Satterthwaite
df (tr M)^2 / tr(M^2). The estimator takes Omega_j = Sigma-hat for every epoch
(anisotropic and cross-correlated noise are thus in the working model); the
design tool (`ident.design`) passes the predicted Omega_j.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["cr2_cov", "bm_df", "leverages"]


def _weighted(d: NDArray, w: NDArray | None):
    sw = np.ones(d.shape[0]) if w is None else np.sqrt(np.asarray(w, dtype=float))
    dw = d * sw[:, None]
    c = np.linalg.inv(dw.T @ dw)
    return sw, dw, c


def _adjust(h: NDArray) -> NDArray:
    """(1 - h)^-1/2, with the Moore-Penrose convention 0 for an epoch of leverage 1 (its residual is 0)."""
    room = 1.0 - h
    return np.where(room > 1e-10, 1.0 / np.sqrt(np.clip(room, 1e-10, None)), 0.0)


def leverages(d: NDArray, w: NDArray | None = None) -> NDArray:
    """h_i = P_ii of the (weighted) displacement design."""
    _, dw, c = _weighted(d, w)
    return np.einsum("ij,jk,ik->i", dw, c, dw)


def cr2_cov(d: NDArray, resid: NDArray, w: NDArray | None = None) -> NDArray:
    """CR2 covariance (4 x 4) of vec K from the design `d` (n, 2; m), the residuals `resid` (n, 2; N) and weights."""
    sw, dw, c = _weighted(d, w)
    h = np.einsum("ij,jk,ik->i", dw, c, dw)
    e = resid * (sw * _adjust(h))[:, None]
    g = (e[:, :, None] * dw[:, None, :]).reshape(d.shape[0], 4)
    bread = np.kron(np.eye(2), c)
    return bread @ (g.T @ g) @ bread


def bm_df(d: NDArray, contrast: NDArray, omega: NDArray, w: NDArray | None = None) -> float:
    """Bell-McCaffrey df of the CR2 variance of ``contrast @ vec K``.

    `omega` is the working residual covariance of the epochs: one (2, 2) matrix
    for all, or (n, 2, 2), one per epoch (N^2).
    """
    sw, dw, c = _weighted(d, w)
    n = d.shape[0]
    p = dw @ c @ dw.T
    resid_maker = np.eye(n) - p
    cvec = np.asarray(contrast, dtype=float).reshape(2, 2)  # [force row, displacement column]
    u = dw @ c @ cvec.T  # u[i, r] = d~_i^T C c_r
    a = u * _adjust(np.diag(p))[:, None]
    omega = np.asarray(omega, dtype=float)
    if omega.ndim == 2:
        m = resid_maker * (a @ omega @ a.T)
    else:
        # m_ik = sum_rs a_is a_kr sum_j M_ij M_kj omega_j,rs: four BLAS products, not an n^3 einsum
        m = np.zeros((n, n))
        for r in range(2):
            for s_ in range(2):
                m += np.outer(a[:, s_], a[:, r]) * ((resid_maker * omega[:, r, s_]) @ resid_maker.T)
    num = np.trace(m) ** 2
    den = float(np.sum(m * m.T))
    return float(num / den) if den > 0 else float(n - 2)

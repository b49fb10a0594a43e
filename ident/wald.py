"""The joint test of several contrasts of the static fit (the 3-D curl: Ka = 0, three numbers) and its
reference distribution under the working model.

With the contrasts' estimate c (q numbers) and their covariance V (the CR2 sandwich, or the classical
Sigma (x) (D^T D)^-1), the statistic is Wald's W = c^T V^-1 c. Its small-sample distribution is not
q F(q, nu) for any one nu: V is a quadratic form in the same epoch errors as c, and under trial-to-trial
gain variability a few epochs dominate both (the 2-D test's t at the Bell-McCaffrey df was conservative
for that reason, `ident.exact`). The reference here is W's own distribution under the fitted working model
(the epoch errors eps_i ~ N(0, Omega_i), independent), by simulation: each draw forms the estimate's error
and its covariance exactly as the fit does, from R eps (the residuals of the same design), and its W; the
p-value is (1 + #{W_draw >= W}) / (1 + draws). It is the multi-constraint counterpart of the exact
reference (Pustejovsky & Tipton's 2018 HTZ test approximates the same distribution by an F; this computes
it). The draws are seeded, so a fit's p-value is reproducible.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .robust import _adjustments, _per_epoch, _sym_power, _weighted

__all__ = ["WaldReference", "wald_statistic", "WALD_DRAWS", "WALD_SEED"]

#: Draws of the reference distribution, and their seed.
WALD_DRAWS = 4000
WALD_SEED = 20261217


def wald_statistic(c: NDArray, v: NDArray) -> float:
    """W = c^T V^-1 c (pseudo-inverse when V is singular)."""
    c = np.asarray(c, dtype=float)
    return float(c @ np.linalg.pinv(np.asarray(v, dtype=float)) @ c)


class WaldReference:
    """W's distribution under H0 for the contrasts `contrasts` (q rows of vec K, row-major) of a static fit
    on the design `d` (n, dof), with working covariances `omega` ((n, dof, dof) or (dof, dof)), fixed epoch
    weights `w`, and the covariance the fit uses: ``"robust"`` (CR2 under `omega`) or ``"classical"``."""

    def __init__(self, d: NDArray, contrasts: NDArray, omega: NDArray, w: NDArray | None = None, *,
                 cov: str = "robust", draws: int = WALD_DRAWS, seed: int = WALD_SEED):
        sw, dw, c = _weighted(np.asarray(d, dtype=float), w)
        n, dof = dw.shape
        omega = np.asarray(omega, dtype=float)
        contrasts = np.atleast_2d(np.asarray(contrasts, dtype=float))
        resid_maker, adj = _adjustments(dw, c, omega if cov == "robust" else None, dof)
        root = _sym_power(_per_epoch(omega, n), 0.5)
        rng = np.random.default_rng(seed)
        q = contrasts.shape[0]
        n_k = dof * dof
        if cov == "robust":  # the contrasts of the sandwich (I (x) C) meat (I (x) C): L = contrasts (I (x) C)
            lift = contrasts @ np.kron(np.eye(dof), c)
        else:  # contrasts (Sigma (x) C) contrasts' = sum_rs Sigma_rs T_rs, T_rs = (A_q C A_p')_rs (A_q: row q as d x d)
            a = contrasts.reshape(q, dof, dof)
            lift = np.einsum("qri,ij,psj->rsqp", a, c, a).reshape(n_k, q * q) / max(n - dof, 1)
        # the draws' products as matrix products over an axis of n epochs (numpy's einsum of these is unblocked)
        to_k = -(c @ dw.T)
        root_t = np.ascontiguousarray(root.transpose(0, 2, 1))
        adj_t = np.ascontiguousarray(adj.transpose(0, 2, 1))
        w_draws = np.empty(draws)
        for lo in range(0, draws, 500):  # blocks of draws keep the memory at n * d^2 * 500 numbers
            b = min(500, draws - lo)
            z = rng.standard_normal((b, n, dof)).transpose(1, 0, 2)  # (n, b, d)
            eps = (z @ root_t).reshape(n, b * dof)  # weighted-regression errors, eps[i] = root_i z_i
            err = (to_k @ eps).reshape(dof, b, dof).transpose(1, 2, 0).reshape(b, n_k)  # vec(K-hat - K), row-major
            e = (resid_maker @ eps).reshape(n, b, dof)
            if cov == "robust":
                u = (e @ adj_t).transpose(1, 0, 2)  # (b, n, d): A_i e_i
                g = (u[:, :, :, None] * dw[None, :, None, :]).reshape(b * n, n_k) @ lift.T  # (b n, q)
                g = g.reshape(b, n, q)
                cv = g.transpose(0, 2, 1) @ g
            else:
                et = e.transpose(1, 0, 2)
                sigma = (et.transpose(0, 2, 1) @ et).reshape(b, n_k)
                cv = (sigma @ lift).reshape(b, q, q)
            cvec = err @ contrasts.T
            w_draws[lo : lo + b] = np.einsum("bi,bij,bj->b", cvec, np.linalg.pinv(cv, hermitian=True), cvec)
        self.draws = np.sort(w_draws)

    def sf(self, w_obs: float) -> float:
        """P(W >= w_obs) under H0: (1 + draws at or above) / (1 + draws)."""
        above = self.draws.size - np.searchsorted(self.draws, w_obs, side="left")
        return float((1 + above) / (1 + self.draws.size))

    def critical(self, alpha: float = 0.05) -> float:
        """The W above which the test rejects at level alpha."""
        return float(np.quantile(self.draws, 1.0 - alpha))

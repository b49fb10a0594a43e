"""Inference helpers shared by the estimators: the curl test and the heteronymous-feedback rule.

The curl is a linear combination c^T theta of the stiffness entries. Its
variance under the multivariate regression F = -D K^T + E is
v = c^T (Sigma (x) (D^T D)^-1) c = tr(Sigma Q), with Q_ab = c_a^T (D^T D)^-1 c_b.
Sigma is estimated with nu = n - 2 degrees of freedom, so v-hat is a weighted
sum of two chi-squares; the t reference distribution takes Satterthwaite's
degrees of freedom nu (tr Sigma Q)^2 / tr((Sigma Q)^2), which lies between
n - 2 and 2n - 4 (= n_obs - p for 2n scalar observations and 4 parameters,
reached when the noise is isotropic and the design balanced), and is exact
when Q has rank one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import special

from protocols.version import SPRINGLIKE_VERSION

__all__ = ["satterthwaite_df", "satterthwaite_sum_df", "t_test", "power", "heteronymous_flag", "format_p", "fit_json",
           "curl_covariance", "curl_test", "joint_curl_test", "t_sf", "t_ppf", "f_sf", "chi2_sf"]


# The reference distributions' tails from scipy.special, the functions scipy.stats evaluates them with (equal
# to the last bit, df = inf included): a fit's p-values then cost no import of scipy.stats (0.54 s of a
# command's 1.4 s start-up).
def t_sf(x, df):
    """Student's t survival function, P(T_df > x)."""
    return special.stdtr(df, -np.asarray(x, dtype=float))


def t_ppf(q, df):
    """Student's t quantile."""
    return special.stdtrit(df, q)


def f_sf(x, dfn, dfd):
    """F(dfn, dfd) survival function."""
    return special.fdtrc(dfn, dfd, x)


def chi2_sf(x, k):
    """Chi-square(k) survival function."""
    return special.chdtrc(k, x)


def satterthwaite_df(sigma: NDArray[np.float64], q: NDArray[np.float64], nu: float) -> float:
    """Satterthwaite degrees of freedom of tr(Sigma-hat Q) with Sigma-hat ~ Wishart(nu, Sigma)/nu."""
    sq = sigma @ q
    num = np.trace(sq) ** 2
    den = np.trace(sq @ sq)
    return float(nu * num / den) if den > 0 else float(nu)


def satterthwaite_sum_df(v1, df1, v2, df2):
    """Welch-Satterthwaite df of a difference of two independent estimates with variances v1, v2."""
    v1, df1, v2, df2 = (np.asarray(x, dtype=float) for x in (v1, df1, v2, df2))
    den = v1**2 / df1 + v2**2 / df2
    return np.where(den > 0, (v1 + v2) ** 2 / np.where(den > 0, den, 1.0), np.minimum(df1, df2))


def t_test(estimate: float, se: float, df: float, *, alpha: float = 0.05) -> tuple[float, tuple[float, float]]:
    """Two-sided p-value of estimate/se against t(df), and the (1 - alpha) CI."""
    if not se > 0:
        return (float("nan"), (float("nan"), float("nan")))
    t = estimate / se
    p = float(2.0 * t_sf(abs(t), df))
    half = float(t_ppf(1.0 - alpha / 2.0, df)) * se
    return p, (estimate - half, estimate + half)


def curl_covariance(cov: NDArray[np.float64], p: int, d: int, offset: int = 1) -> NDArray[np.float64] | None:
    """Covariance of the curl's components from the covariance of a regression's coefficients.

    The coefficients are (p, d), one column per force component, vectorised column by column (all of F1's
    p, then F2's...), and K[i, j] is minus the coefficient of row `offset` + j in column i. None for d = 1.
    """
    from .stiffness import CURL_CONTRASTS

    if d == 1:
        return None
    c = CURL_CONTRASTS[d]  # on vec K, row-major: index i d + j
    rows = np.array([i * p + offset + j for i in range(d) for j in range(d)])
    full = np.zeros((c.shape[0], cov.shape[0]))
    full[:, rows] = -c
    return full @ cov @ full.T


def joint_curl_test(curl, curl_cov, df: float) -> float:
    """p of the joint test of curl = 0 (3-D): W = c^T V^-1 c, W / 3 against F(3, df) (chi-square(3) / 3 for an
    infinite df)."""
    from .wald import wald_statistic

    w = wald_statistic(np.asarray(curl, dtype=float), np.asarray(curl_cov, dtype=float))
    if not np.isfinite(w):
        return float("nan")
    q = len(np.ravel(curl))
    return float(chi2_sf(w, q) if not np.isfinite(df) else f_sf(w / q, q, df))


def curl_test(curl, curl_cov, df: float, alpha: float = 0.05):
    """The curl's test from its covariance and df: in the plane (p, (lo, hi)) of the two-sided t test; in
    space (p of the joint F(3, df) test, (3, 2) t intervals per component); for a joint (None, None)."""
    if curl is None or curl_cov is None:
        return None, None
    if np.ndim(curl) == 0:
        return t_test(float(curl), float(np.sqrt(max(curl_cov[0, 0], 0.0))), df, alpha=alpha)
    se = np.sqrt(np.clip(np.diag(curl_cov), 0.0, None))
    crit = float(t_ppf(1.0 - alpha / 2.0, df))
    curl = np.asarray(curl, dtype=float)
    return joint_curl_test(curl, curl_cov, df), np.column_stack([curl - crit * se, curl + crit * se])


def heteronymous_flag(curl_p: float | None, antisym_ratio: float, *, alpha: float = 0.05,
                      min_ratio: float = 0.05) -> bool:
    """DESIGN.md's rule: the curl is significant (p < alpha) and not negligible (ratio >= min_ratio)."""
    if curl_p is None or not np.isfinite(curl_p):
        return False
    return bool(curl_p < alpha and antisym_ratio >= min_ratio)


def format_p(p: float | None) -> str:
    """'p = 0.0123', 'p < 1e-30' or 'p n/a'."""
    if p is None or not np.isfinite(p):
        return "p n/a"
    if p < 1e-30:
        return "p < 1e-30"
    return f"p = {p:.3g}"


def _listed(x):
    return None if x is None else (np.asarray(x).tolist() if not isinstance(x, (float, int)) else x)


def fit_json(*, method: str, n_epochs: int, stiffness, K_se, curl_se, curl_p, curl_ci, alpha: float,
             min_ratio: float, source: str, B=None, M=None, coordinates: str = "endpoint") -> dict:
    """DESIGN.md's `fit --json` object, with its keys in order (the estimators add their own after these).

    By the degrees of freedom d: in the plane the curl (a number), its SE, CI and p, ka, k_ratio and the
    ellipse; in space the curl vector, its SEs, one CI per component (3 x 2) and the p of the joint test
    of Ka = 0, and the ellipsoid; for a joint (d = 1) no curl, no ellipse and no flag.
    """
    k = stiffness
    d = k.dof
    out = {"method": method, "dof": d, "coordinates": coordinates, "n_epochs": n_epochs, "K": k.K.tolist(),
           "K_se": np.asarray(K_se).tolist(), "Ks": k.Ks.tolist(), "Ka": k.Ka.tolist()}
    if d == 2:
        out.update({"ka": k.ka, "curl": k.curl, "curl_se": curl_se, "curl_ci": None if curl_ci is None else list(curl_ci),
                    "curl_p": curl_p})
    elif d == 3:
        out.update({"curl": k.curl.tolist(), "curl_se": _listed(curl_se), "curl_ci": _listed(curl_ci), "curl_p": curl_p})
    out["antisym_ratio"] = k.antisym_ratio
    if d == 2:
        out.update({"k_ratio": k.k_ratio, "ellipse": k.ellipse.to_dict()})
    elif d == 3:
        out["ellipsoid"] = k.ellipsoid.to_dict()
    out.update({"B": None if B is None else np.asarray(B).tolist(), "M": None if M is None else np.asarray(M).tolist()})
    if d > 1:
        out["heteronymous_feedback"] = heteronymous_flag(curl_p, k.antisym_ratio, alpha=alpha, min_ratio=min_ratio)
    out.update({"alpha": alpha, "min_ratio": min_ratio, "source": source, "springlike_version": SPRINGLIKE_VERSION})
    return out


def power(curl: float, se: float, df: float, alpha: float = 0.05, *, reported_se: float | None = None,
          variance_df: float | None = None) -> float:
    """Power of the two-sided t-test of curl = 0 when the true curl is `curl`.

    `se` is the true SD of the estimate and `df` the test's degrees of freedom.
    When the estimator's variance is not unbiased (`reported_se`, sqrt of its
    expectation) or has other df than the test uses (`variance_df`), the
    statistic is t'_nu(curl / se) / sqrt(reported_se^2 / se^2) (design step 6).
    """
    from scipy import stats  # the noncentral t: design only

    crit = t_ppf(1 - alpha / 2, df)
    nu = df if variance_df is None else variance_df
    if reported_se is not None and se > 0:
        crit = crit * reported_se / se
    lam = abs(curl) / se
    upper = float(stats.nct.sf(crit, nu, lam))
    lower = float(stats.nct.cdf(-crit, nu, lam))  # the wrong-sign tail; scipy returns nan once it underflows
    return min(1.0, upper + (lower if np.isfinite(lower) else 0.0))

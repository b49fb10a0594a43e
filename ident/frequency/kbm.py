"""What the frequency-response and impulse-response fits share: K, B, M (d x d, d = 1, 2 or 3) with standard
errors, the curl's covariance and test, the common JSON keys and the summary's parameter lines.

The curl's covariance (`curl_cov`) is that of its components, CURL_CONTRASTS[d] Cov(vec K) CURL_CONTRASTS[d]^T
(`curl_cov_of`): 1 x 1 in the plane, 3 x 3 in space, None for one coordinate. Its test is
`ident.inference.curl_test`: the t test in the plane, the joint F(3, df) test of Ka = 0 with a t interval per
component in space, none for a joint.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from ..inference import curl_test, fit_json, satterthwaite_sum_df
from ..stiffness import CURL_CONTRASTS, Stiffness
from ..text import curl_lines, ellipse_lines, matrix_rows, posture_text, truth_lines, units_of

__all__ = ["KbmFitMixin", "curl_cov_of", "kbm_minus", "curl_df_minus"]


def curl_cov_of(cov_k: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The curl components' covariance from Cov(vec K) (row-major, d^2 x d^2); None for d = 1."""
    d = int(round(np.sqrt(cov_k.shape[0])))
    if d == 1:
        return None
    c = CURL_CONTRASTS[d]
    return c @ cov_k @ c.T


def kbm_minus(fit, empty) -> dict:
    """K, B, M of a `KbmFitMixin` fit minus the calibration's, their SEs in quadrature and the curl's
    covariances summed (the two recordings are independent)."""
    out = {"curl_cov": None if fit.curl_cov is None else fit.curl_cov + empty.curl_cov}
    for name in ("K", "B", "M"):
        out[name] = getattr(fit, name) - getattr(empty, name)
        out[f"{name}_se"] = np.hypot(getattr(fit, f"{name}_se"), getattr(empty, f"{name}_se"))
    return out


def curl_df_minus(fit, df: float, empty, empty_df: float) -> float:
    """Welch-Satterthwaite df of the curl test of a fit minus a calibration: weighted by the curl's variances
    (the smallest of the components' in space), or by K's for one coordinate (which has no curl)."""
    if fit.curl_cov is None:
        return float(satterthwaite_sum_df(fit.K_se[0, 0] ** 2, df, empty.K_se[0, 0] ** 2, empty_df))
    return float(np.min(satterthwaite_sum_df(np.diag(fit.curl_cov), df, np.diag(empty.curl_cov), empty_df)))


@dataclass(frozen=True, eq=False)
class KbmFitMixin:
    """The fields the two fits share; a subclass adds its own, `method` and the property `test_df` (the df of
    the curl's test and of K's and M's intervals; `B_test_df` of B's, by default the same)."""

    K: NDArray[np.float64]
    K_se: NDArray[np.float64]
    B: NDArray[np.float64]
    B_se: NDArray[np.float64]
    M: NDArray[np.float64]
    M_se: NDArray[np.float64]
    curl_cov: NDArray[np.float64] | None  # (1, 1) in the plane, (3, 3) in space, None for d = 1
    source: str

    @property
    def n_coordinates(self) -> int:
        """d: K, B and M are d x d (1 a joint or one axis, 2 the plane, 3 space)."""
        return int(np.shape(self.K)[0])

    @property
    def coordinates(self) -> str:
        return self.metadata.get("coordinates", "endpoint") if isinstance(self.metadata, dict) else "endpoint"

    @property
    def B_test_df(self) -> float:
        return self.test_df

    @property
    def stiffness(self) -> Stiffness:
        return Stiffness(self.K)

    @property
    def curl_se(self):
        """The curl's SE: a number in the plane, one per component (3,) in space, None for one coordinate."""
        if self.curl_cov is None:
            return None
        se = np.sqrt(np.clip(np.diag(self.curl_cov), 0.0, None))
        return float(se[0]) if self.n_coordinates == 2 else se

    def curl_test(self, alpha: float = 0.05):
        """In the plane (p, (lo, hi)) of the t test; in space (p of the joint F(3, df) test, (3, 2) t intervals);
        (None, None) for one coordinate."""
        return curl_test(self.stiffness.curl, self.curl_cov, self.test_df, alpha)

    def conf_int(self, alpha: float = 0.05) -> dict[str, NDArray[np.float64]]:
        """t (1 - alpha) intervals of K, B, M ({'K': (d, d, 2), ...}): K and M at `test_df`, B at `B_test_df`."""
        out = {}
        for name in ("K", "B", "M"):
            q = stats.t.ppf(1 - alpha / 2, self.B_test_df if name == "B" else self.test_df)
            est, se = getattr(self, name), getattr(self, f"{name}_se")
            out[name] = np.stack([est - q * se, est + q * se], axis=-1)
        return out

    def _kbm_dict(self, alpha: float, min_ratio: float) -> dict[str, Any]:
        p, ci = self.curl_test(alpha)
        out = fit_json(method=self.method, n_epochs=0, stiffness=self.stiffness, K_se=self.K_se, curl_se=self.curl_se,
                       curl_p=p, curl_ci=ci, alpha=alpha, min_ratio=min_ratio, source=self.source, B=self.B, M=self.M,
                       coordinates=self.coordinates)
        return {**out, "B_se": self.B_se.tolist(), "M_se": self.M_se.tolist(),
                **({"curl_df": self.test_df} if self.n_coordinates > 1 else {"df": self.test_df}),
                "variant": self.method}

    def _kbm_head(self, title: str) -> str:
        who = posture_text(self.metadata) if isinstance(self.metadata, dict) else ""
        return f"springlike {title} fit: {self.source}" + (f"   {who}" if who else "")

    def _kbm_lines(self, alpha: float, min_ratio: float = 0.05) -> list[str]:
        """The K, B, M tables, the ellipse (ellipsoid), the curl's test and the synthetic truth, in the units of
        the fit's coordinates."""
        u = units_of(self.coordinates)
        level = f"{100 * (1 - alpha):g}% CI"
        ci = self.conf_int(alpha)
        lines = []
        titles = (("Stiffness", "K"), ("Viscosity", "B"), ("Inertia" if u["M"] == "kg m^2" else "Mass", "M"))
        for title, name in titles:
            lines += matrix_rows(title, name, getattr(self, name), getattr(self, f"{name}_se"), ci[name], u[name], level)
        lines.append("")
        k = self.stiffness
        lines += ellipse_lines(k, u["K"])
        p, curl_ci = self.curl_test(alpha)
        how = f"t, df = {self.test_df:.0f}" if k.dof == 2 else f"F(3, {self.test_df:.0f})"
        lines += curl_lines(k, p, curl_ci, self.curl_se, u["K"], level, how, alpha=alpha, min_ratio=min_ratio)
        lines += truth_lines(self.metadata if isinstance(self.metadata, dict) else {},
                             {name: getattr(self, name) for name in ("K", "B", "M")})
        return lines

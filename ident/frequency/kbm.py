"""What the frequency-response and impulse-response fits share: K, B, M with standard errors, the
curl's t test, the common JSON keys and the summary's parameter lines."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..inference import fit_json, format_p, t_test
from ..stiffness import Stiffness

__all__ = ["KbmFitMixin"]


def kbm_minus(fit, empty) -> dict:
    """K, B, M of a `KbmFitMixin` fit minus the calibration's, and their SEs (and the curl's) in quadrature."""
    out = {"curl_se": float(np.hypot(fit.curl_se, empty.curl_se))}
    for name in ("K", "B", "M"):
        out[name] = getattr(fit, name) - getattr(empty, name)
        out[f"{name}_se"] = np.hypot(getattr(fit, f"{name}_se"), getattr(empty, f"{name}_se"))
    return out


@dataclass(frozen=True, eq=False)
class KbmFitMixin:
    """The fields the two fits share; a subclass adds its own, `method` and the property `test_df`."""

    K: NDArray[np.float64]
    K_se: NDArray[np.float64]
    B: NDArray[np.float64]
    B_se: NDArray[np.float64]
    M: NDArray[np.float64]
    M_se: NDArray[np.float64]
    curl_se: float
    source: str

    @property
    def stiffness(self) -> Stiffness:
        return Stiffness(self.K)

    def curl_test(self, alpha: float = 0.05):
        return t_test(self.stiffness.curl, self.curl_se, self.test_df, alpha=alpha)

    def _kbm_dict(self, alpha: float, min_ratio: float) -> dict[str, Any]:
        p, ci = self.curl_test(alpha)
        out = fit_json(method=self.method, n_epochs=0, stiffness=self.stiffness, K_se=self.K_se, curl_se=self.curl_se,
                       curl_p=p, curl_ci=ci, alpha=alpha, min_ratio=min_ratio, source=self.source, B=self.B, M=self.M)
        return {**out, "B_se": self.B_se.tolist(), "M_se": self.M_se.tolist(), "curl_df": self.test_df,
                "variant": self.method}

    def _kbm_lines(self, alpha: float) -> list[str]:
        lines = []
        for name, unit in (("K", "N/m"), ("B", "N s/m"), ("M", "kg")):
            est, se = getattr(self, name), getattr(self, f"{name}_se")
            lines.append(f"{name} ({unit}):  " + "   ".join(
                f"{name}{a}{b} {est[i, j]:9.3f} +/- {se[i, j]:.3f}" for i, a in enumerate("xy") for j, b in enumerate("xy")))
        k = self.stiffness
        p, (lo, hi) = self.curl_test(alpha)
        lines += ["", f"curl = {k.curl:.2f} +/- {self.curl_se:.2f} N/m, {format_p(p)}, CI [{lo:.2f}, {hi:.2f}]; "
                      f"||Ka||/||Ks|| = {k.antisym_ratio:.3g}"]
        return lines

"""One-row tables of fit results, for batch reports (`to_frame`)."""

from __future__ import annotations

from typing import Any

import pandas as pd

__all__ = ["fit_row"]

_ENTRIES = (("xx", 0, 0), ("xy", 0, 1), ("yx", 1, 0), ("yy", 1, 1))


def fit_row(fit: Any, *, alpha: float = 0.05, min_ratio: float = 0.05) -> pd.DataFrame:
    """Flatten a fit's `to_dict()` into the columns of DESIGN.md's batch table."""
    d = fit.to_dict(alpha=alpha, min_ratio=min_ratio)
    k = fit.stiffness
    row: dict[str, Any] = {"method": d["method"], "variant": getattr(fit, "variant", None), "n_epochs": d["n_epochs"]}
    for name in ("K", "B", "M"):
        mat, se = d.get(name), d.get(f"{name}_se")
        for suffix, i, j in _ENTRIES:
            row[f"{name}{suffix}"] = None if mat is None else mat[i][j]
            if name == "K" or se is not None:
                row[f"{name}{suffix}_se"] = None if se is None else se[i][j]
    l1, l2 = k.eigenvalues
    row.update(l1=float(l1), l2=float(l2), size=d["ellipse"]["size"], shape=d["ellipse"]["shape"],
               orientation_deg=d["ellipse"]["orientation_deg"], ka=d["ka"], curl=d["curl"], curl_se=d["curl_se"],
               curl_p=d["curl_p"], antisym_ratio=d["antisym_ratio"], k_ratio=d["k_ratio"],
               heteronymous_feedback=d["heteronymous_feedback"], alpha=alpha, min_ratio=min_ratio, source=d["source"])
    return pd.DataFrame([row])

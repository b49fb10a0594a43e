"""One-row tables of fit results, for batch reports (`to_frame`), in 1, 2 or 3 coordinates.

Every row has the columns of the plane (Kxx, Kxy, Kyx, Kyy, l1, l2, the ellipse, ka, curl...) and those of
space (Kxz ... Kzz, l3, the curl vector curl_x, curl_y, curl_z), so that one table holds fits of any
number of coordinates: a joint's K is Kxx, and what a fit has not (a joint's curl, the plane's z entries)
is empty. `dof` and `coordinates` say which.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from protocols.recording import AXES

__all__ = ["fit_row", "matrix_entries", "ENTRY_COLUMNS", "stiffness_columns"]


def matrix_entries(name: str) -> list[tuple[str, int, int]]:
    """(column, i, j) of a matrix's entries: the plane's four, then space's five more."""
    plane = [(f"{name}{AXES[i]}{AXES[j]}", i, j) for i in range(2) for j in range(2)]
    space = [(f"{name}{AXES[i]}{AXES[j]}", i, j) for i in range(3) for j in range(3) if 2 in (i, j)]
    return plane + space


#: The K entry columns, in table order.
ENTRY_COLUMNS = [c for c, _, _ in matrix_entries("K")]


def stiffness_columns(d: dict, stiffness) -> dict[str, Any]:
    """The columns of a fit's K, its eigenvalues, ellipse, curl and flag, from its `to_dict()` `d`."""
    k = stiffness
    dof = k.dof
    row: dict[str, Any] = {"dof": dof, "coordinates": d.get("coordinates", "endpoint")}
    for col, i, j in matrix_entries("K"):
        row[col] = d["K"][i][j] if i < dof and j < dof else None
    ev = [float(v) for v in k.eigenvalues]
    row.update({f"l{n + 1}": (ev[n] if n < dof else None) for n in range(3)})
    ellipse = d.get("ellipse") or {}
    row.update(size=ellipse.get("size"), shape=ellipse.get("shape"), orientation_deg=ellipse.get("orientation_deg"))
    if dof == 2 and not k.definite:  # an indefinite Ks has no ellipse (its "size" would be negative)
        row.update(size=None, shape=None, orientation_deg=None)
    row.update(ka=d.get("ka"), curl=d.get("curl") if dof == 2 else None,
               curl_se=d.get("curl_se") if dof == 2 else None, curl_p=d.get("curl_p"),
               antisym_ratio=d["antisym_ratio"])
    curl = d.get("curl") if dof == 3 else None
    row.update({f"curl_{a}": (None if curl is None else curl[n]) for n, a in enumerate(AXES)})
    row["flag"] = bool(d.get("heteronymous_feedback", False))
    return row


def fit_row(fit: Any, *, alpha: float = 0.05, min_ratio: float = 0.05) -> pd.DataFrame:
    """Flatten a fit's `to_dict()` into the columns of DESIGN.md's batch table."""
    d = fit.to_dict(alpha=alpha, min_ratio=min_ratio)
    k = fit.stiffness
    row: dict[str, Any] = {"method": d["method"], "variant": getattr(fit, "variant", None), "n_epochs": d["n_epochs"]}
    for name in ("K", "B", "M"):
        mat, se = d.get(name), d.get(f"{name}_se")
        for col, i, j in matrix_entries(name):
            inside = i < k.dof and j < k.dof
            row[col] = None if mat is None or not inside else mat[i][j]
            if name == "K" or se is not None:
                row[f"{col}_se"] = None if se is None or not inside else se[i][j]
    cols = stiffness_columns(d, k)
    cols.pop("flag")
    row.update(cols)
    row.update(k_ratio=d.get("k_ratio"), heteronymous_feedback=d.get("heteronymous_feedback", False), alpha=alpha,
               min_ratio=min_ratio, source=d["source"])
    return pd.DataFrame([row])

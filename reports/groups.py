"""Group statistics of a study: per condition and per subject, from a batch's results table (issue 29, item 2).

`group_statistics` takes the table ``springlike report`` writes to ``results.csv`` (one row per recording;
its ``condition`` column holds each recording's metadata ``condition``, or the ``--group-by KEY`` value,
and ``subject`` its subject) and returns ``groups.csv``'s rows:

- one row per condition (``level = "condition"``) and one per subject within each condition
  (``level = "subject"``): ``n`` fitted recordings, ``n_failed`` error rows (excluded from everything
  else, only counted), ``n_subjects``; and for every K entry, the curl (``curl`` in the plane,
  ``curl_x, curl_y, curl_z`` in space) and ``antisym_ratio``: ``<q>_mean``, ``<q>_ci_low``, ``<q>_ci_high``,
  the mean's 95 % CI with Student's t on n - 1 df over the recordings (NaN for n < 2);
- per condition, the test of the curl across subjects: each subject's mean curl, then a one-sample t
  (scipy.stats.ttest_1samp, n_subjects - 1 df; in space Hotelling's T^2 on the curl vector, F(3, n - 3));
  when some subject has repeated recordings in the condition, also statsmodels' MixedLM
  (curl ~ 1, groups = subject; REML) and its intercept's p (in the plane only), its z referred to Student's
  t on n_subjects - 1 df (statsmodels' normal reference is anti-conservative on a handful of subjects). ``curl_p`` is the MixedLM's
  p when it was fitted and converged, else the t's; ``curl_p_holm`` is it Holm-adjusted across conditions
  (statsmodels' multipletests). What a test could not do, and every warning MixedLM raised (its
  convergence on a handful of subjects), is in the row's ``notes``, not silenced.

A recording without a subject counts as a subject of its own (its file). statsmodels is imported here only
when the statistics are computed.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["group_statistics", "write_groups", "curl_quantities", "mean_ci", "GROUP_COLUMNS"]

#: The leading columns of ``groups.csv`` (the statistics' columns follow, then the curl test's).
GROUP_COLUMNS = ["level", "group_by", "condition", "subject", "n", "n_failed", "n_subjects"]
_TEST_COLUMNS = ["curl_test", "curl_stat", "curl_df", "curl_t_p", "curl_mixedlm_p", "curl_p", "curl_p_holm", "notes"]
_CURL_3D = ["curl_x", "curl_y", "curl_z"]


def mean_ci(values: Sequence[float], *, level: float = 0.95) -> tuple[float, float, float]:
    """Mean and its `level` CI (Student's t, n - 1 df) of the finite `values`; the CI is NaN for n < 2."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    m = float(x.mean())
    if x.size < 2:
        return m, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return m, m - half, m + half


def _numbers(frame: pd.DataFrame, cols: list[str]) -> pd.DataFrame:
    """`cols` of `frame` as floats (missing and non-numbers NaN)."""
    return frame[cols].apply(pd.to_numeric, errors="coerce").astype(float)


def _finite_any(table: pd.DataFrame, col: str) -> bool:
    return col in table.columns and bool(np.isfinite(_numbers(table, [col])).to_numpy().any())


def curl_quantities(table: pd.DataFrame) -> list[str]:
    """The columns summarised for `table`'s fitted rows: the K entries, curl (or its 3-D components), antisym_ratio."""
    from ident.frames import ENTRY_COLUMNS

    cols = [c for c in ENTRY_COLUMNS if _finite_any(table, c)]
    cols += [c for c in ["curl", *_CURL_3D] if _finite_any(table, c)]
    return cols + (["antisym_ratio"] if "antisym_ratio" in table.columns else [])


def _labels(series: pd.Series) -> list[str | None]:
    """Each value as a label (None when missing or empty)."""
    out: list[str | None] = []
    for v in series.tolist():
        missing = v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA or str(v) == ""
        out.append(None if missing else str(v))
    return out


def _sorted(keys) -> list:
    """Distinct labels in order, a missing label (None) last."""
    present = sorted({k for k in keys if k is not None})
    return present + ([None] if None in set(keys) else [])


def _curl_test(curl: np.ndarray, curl3: np.ndarray, units: np.ndarray) -> dict:
    """The curl's test across subjects in one condition's fitted rows: `curl` (n,) the plane's, `curl3` (n, 3)
    space's, `units` each row's subject."""
    from scipy import stats

    out = {c: math.nan for c in _TEST_COLUMNS}
    out.update(curl_test="", notes="")
    notes: list[str] = []
    plane = bool(np.isfinite(curl).any())
    if not plane and not np.isfinite(curl3).all(axis=1).any():
        out["notes"] = "no curl to test (one coordinate, or no fitted recording)"
        return out
    x = curl[:, None] if plane else curl3
    keep = np.isfinite(x).all(axis=1)
    x, units = x[keep], units[keep]
    names, index, counts = np.unique(units, return_inverse=True, return_counts=True)
    n_sub = len(names)
    per_subject = np.stack([np.bincount(index, weights=x[:, j], minlength=n_sub) for j in range(x.shape[1])],
                           axis=1) / counts[:, None]
    repeated = bool((counts > 1).any())
    if plane:
        out["curl_test"] = "t"
        if n_sub < 2:
            notes.append(f"one-sample t: needs 2 subjects, {n_sub} here")
        else:
            means = per_subject[:, 0]
            if np.ptp(means) == 0:
                notes.append("one-sample t: every subject's mean curl is the same; no test")
            else:
                res = stats.ttest_1samp(means, 0.0)
                out.update(curl_stat=float(res.statistic), curl_df=float(n_sub - 1), curl_t_p=float(res.pvalue))
        if repeated and n_sub >= 2:
            out["curl_test"] = "mixedlm"
            p, mixed_notes = _mixedlm_p(x[:, 0], units)
            out["curl_mixedlm_p"] = p
            notes += mixed_notes
        out["curl_p"] = out["curl_mixedlm_p"] if out["curl_test"] == "mixedlm" else out["curl_t_p"]
        if out["curl_test"] == "mixedlm" and (not math.isfinite(out["curl_p"])
                                              or "MixedLM did not converge" in notes):
            out["curl_test"], out["curl_p"] = "t", out["curl_t_p"]
            notes.append("curl_p is the one-sample t's (MixedLM gave no converged p)")
    else:  # space: Hotelling's T^2 of the per-subject mean curl vectors
        out["curl_test"] = "hotelling"
        p_dim = x.shape[1]
        if n_sub <= p_dim:
            notes.append(f"Hotelling T^2: needs more than {p_dim} subjects, {n_sub} here")
        else:
            m, s = per_subject.mean(axis=0), np.cov(per_subject, rowvar=False)
            try:
                t2 = float(n_sub * m @ np.linalg.solve(s, m))
            except np.linalg.LinAlgError:
                notes.append("Hotelling T^2: the subjects' curl vectors are degenerate; no test")
            else:
                f = t2 * (n_sub - p_dim) / (p_dim * (n_sub - 1))
                out.update(curl_stat=f, curl_df=float(n_sub - p_dim), curl_t_p=float(stats.f.sf(f, p_dim, n_sub - p_dim)))
        if repeated:
            notes.append("MixedLM: not fitted to the 3-D curl vector (the test is on per-subject means)")
        out["curl_p"] = out["curl_t_p"]
    out["notes"] = "; ".join(notes)
    return out


def _mixedlm_p(curl: np.ndarray, units: np.ndarray) -> tuple[float, list[str]]:
    """MixedLM (curl ~ 1, random intercept per subject, REML): its intercept's p (its z on t(n_subjects - 1))
    and what it warned about."""
    from scipy import stats
    from statsmodels.regression.mixed_linear_model import MixedLM

    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            fit = MixedLM(curl, np.ones((len(curl), 1)), groups=units).fit(reml=True)
            # the intercept's z on Student's t with n_subjects - 1 df, not statsmodels' normal p: over 200
            # null studies of 5 subjects x 3 recordings the normal p rejected 0.11 at 0.05, this one 0.045
            # (tests/reports/test_groups.py); in a balanced design with the subjects' variance above zero it is exact
            df = len(set(units.tolist())) - 1
            p = float(2.0 * stats.t.sf(abs(float(np.asarray(fit.tvalues)[0])), df))
            if not getattr(fit, "converged", True):
                notes.append("MixedLM did not converge")
        except (np.linalg.LinAlgError, ValueError) as exc:
            p = math.nan
            notes.append(f"MixedLM failed: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
    for w in caught:  # a boundary or non-converged fit on a few subjects: said in the row, not hidden
        text = f"MixedLM {w.category.__name__}: {' '.join(str(w.message).split())}"
        if text not in notes:
            notes.append(text)
    return (p if math.isfinite(p) else math.nan), notes


def _stats(values: np.ndarray, quantities: list[str]) -> dict:
    """Mean and CI of each column of `values` (rows: recordings), named by `quantities`."""
    out = {}
    for j, q in enumerate(quantities):
        m, lo, hi = mean_ci(values[:, j])
        out.update({f"{q}_mean": m, f"{q}_ci_low": lo, f"{q}_ci_high": hi})
    return out


def group_statistics(table: pd.DataFrame, *, group_by: str = "condition") -> pd.DataFrame:
    """``groups.csv``'s rows from a batch's results `table` (see the module's docstring).

    Parameters
    ----------
    table : DataFrame
        The batch table (``results.csv``): ``subject``, ``error``, ``file``, the K entries (N/m, or N m/rad
        for a joint), ``curl`` (N/m) or ``curl_x, curl_y, curl_z``, ``antisym_ratio``, and the condition
        labels in the column `group_by` when the table has one, else in ``condition``.
    group_by : str
        The metadata key the conditions come from (written in each row's ``group_by``).

    Returns
    -------
    DataFrame
        ``GROUP_COLUMNS``, then ``<q>_mean, <q>_ci_low, <q>_ci_high`` for each of `curl_quantities`, then the
        curl test's ``curl_test`` (t, mixedlm or hotelling), ``curl_stat`` (t, or F), ``curl_df``, ``curl_t_p``,
        ``curl_mixedlm_p``, ``curl_p``, ``curl_p_holm`` and ``notes``; NaN where there is nothing to compute.
    """
    from statsmodels.stats.multitest import multipletests

    column = group_by if group_by in table.columns else "condition"
    n_rows = len(table)

    def labels(col: str) -> np.ndarray:
        return np.array(_labels(table[col]) if col in table.columns else [None] * n_rows, dtype=object)

    conditions, subjects, files = labels(column), labels("subject"), labels("file")
    units = np.array([s if s is not None else (f or f"recording {i}") for i, (s, f) in enumerate(zip(subjects, files))],
                     dtype=object)
    failed = labels("error") != None  # noqa: E711 (elementwise)
    quantities = curl_quantities(table[~failed])
    values = _numbers(table, quantities).to_numpy()
    nan = np.full(n_rows, np.nan)
    curl = _numbers(table, ["curl"])["curl"].to_numpy() if "curl" in table.columns else nan
    curl3 = (_numbers(table, _CURL_3D).to_numpy() if all(c in table.columns for c in _CURL_3D)
             else np.full((n_rows, 3), np.nan))
    records: list[dict] = []
    for cond in _sorted(list(conditions)):
        in_cond = conditions == cond
        ok = in_cond & ~failed
        base = {"level": "condition", "group_by": group_by, "condition": cond, "subject": None, "n": int(ok.sum()),
                "n_failed": int((in_cond & failed).sum()), "n_subjects": len(set(units[ok]))}
        records.append({**base, **_stats(values[ok], quantities),
                        **_curl_test(curl[ok], curl3[ok], units[ok].astype(str))})
        for unit in _sorted(list(units[in_cond])):
            mine = in_cond & (units == unit)
            records.append({"level": "subject", "group_by": group_by, "condition": cond, "subject": unit,
                            "n": int((mine & ~failed).sum()), "n_failed": int((mine & failed).sum()),
                            "n_subjects": 1 if (mine & ~failed).any() else 0,
                            **_stats(values[mine & ~failed], quantities)})
    stat_cols = [f"{q}_{s}" for q in quantities for s in ("mean", "ci_low", "ci_high")]
    out = pd.DataFrame(records, columns=GROUP_COLUMNS + stat_cols + _TEST_COLUMNS)
    is_cond = (out["level"] == "condition").to_numpy()
    p = pd.to_numeric(out["curl_p"], errors="coerce").to_numpy(dtype=float)
    tested = is_cond & np.isfinite(p)
    holm = np.full(len(out), np.nan)
    if tested.any():
        holm[tested] = multipletests(p[tested], method="holm")[1]
    out["curl_p_holm"] = holm
    for col in ("level", "group_by", "condition", "subject", "curl_test", "notes"):
        out[col] = out[col].astype("string")
    return out


def write_groups(groups: pd.DataFrame, path: str | Path, *, force: bool = False) -> Path:
    """Write `groups` (from `group_statistics`) to `path` (CSV) atomically."""
    from protocols import atomic_path

    with atomic_path(path, force=force) as tmp:
        groups.to_csv(tmp, index=False)
    return Path(path)

"""The dynamic fit's text summary."""

from __future__ import annotations

import numpy as np

from ..inference import format_p, heteronymous_flag
from ..text import ellipse_lines, matrix_rows, posture_text

__all__ = ["dynamic_summary"]


def dynamic_summary(fit, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
    k = fit.stiffness
    who = posture_text(fit.metadata)
    lines = [f"springlike dynamic fit ({fit.variant}): {fit.source}" + (f"   {who}" if who else "")]
    lines.append(f"{fit.n_samples} samples after a {fit.cutoff:g} Hz zero-phase low-pass on position and force; "
                 f"delay {1e3 * fit.delay:g} ms")
    lines.append(f"covariance: {fit.cov_type}")
    lines.append("")
    ci = fit.conf_int(alpha)
    level = f"{100 * (1 - alpha):g}% CI"
    for title, name, unit in (("Stiffness", "K", "N/m"), ("Viscosity", "B", "N s/m"), ("Mass", "M", "kg")):
        lines += matrix_rows(title, name, getattr(fit, name), getattr(fit, f"{name}_se"), ci[name], unit, level)
    lines.append("")
    lines += ellipse_lines(k)
    p, (lo, hi) = fit.curl_test(alpha)
    lines.append(f"Curl part Ka          ka = {k.ka:.2f} N/m, curl = {k.curl:.2f} +/- {fit.curl_se:.2f} N/m, "
                 f"{format_p(p)} (z), CI [{lo:.2f}, {hi:.2f}]")
    lines.append(f"  ||Ka||/||Ks|| = {k.antisym_ratio:.3g}")
    flagged = heteronymous_flag(p, k.antisym_ratio, alpha=alpha, min_ratio=min_ratio)
    lines.append("Heteronymous feedback: " + ("FLAGGED" if flagged else "not flagged")
                 + f" (alpha = {alpha:g}, min_ratio = {min_ratio:g})")
    truth = fit.metadata.get("truth") if isinstance(fit.metadata.get("truth"), dict) else None
    if truth and all(key in truth for key in ("K", "B", "M")):
        lines.append("")
        for name in ("K", "B", "M"):
            tv = np.asarray(truth[name], dtype=float)
            rel = np.linalg.norm(getattr(fit, name) - tv) / max(np.linalg.norm(tv), 1e-300)
            lines.append(f"Ground truth (synthetic) {name}: " + np.array2string(tv, precision=3).replace("\n", "")
                         + f"; relative error {100 * rel:.2f} %")
    return "\n".join(lines)

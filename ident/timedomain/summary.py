"""The dynamic fit's text summary."""

from __future__ import annotations

import numpy as np

from ..text import curl_lines, ellipse_lines, matrix_rows, posture_text, truth_lines, units_of

__all__ = ["dynamic_summary"]


def dynamic_summary(fit, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
    k = fit.stiffness
    u = units_of(fit.metadata)
    who = posture_text(fit.metadata)
    lines = [f"springlike dynamic fit ({fit.variant}): {fit.source}" + (f"   {who}" if who else "")]
    lines.append(f"{fit.n_samples} samples after a {fit.cutoff:g} Hz zero-phase low-pass on position and force; "
                 f"delay {1e3 * fit.delay:g} ms")
    lines.append(f"covariance: {fit.cov_type}")
    lines.append("")
    ci = fit.conf_int(alpha)
    level = f"{100 * (1 - alpha):g}% CI"
    titles = (("Stiffness", "K"), ("Viscosity", "B"), ("Inertia" if u["M"] == "kg m^2" else "Mass", "M"))
    for title, name in titles:
        lines += matrix_rows(title, name, getattr(fit, name), getattr(fit, f"{name}_se"), ci[name], u[name], level)
    lines.append("")
    lines += ellipse_lines(k, u["K"])
    p, curl_ci = fit.curl_test(alpha)
    how = "z" if not np.isfinite(fit.df) else f"t, df = {fit.df:.0f}"
    if k.dof == 3:
        how = "chi-square(3)" if not np.isfinite(fit.df) else f"F(3, {fit.df:.0f})"
    lines += curl_lines(k, p, curl_ci, fit.curl_se, u["K"], level, how, alpha=alpha, min_ratio=min_ratio)
    lines += truth_lines(fit.metadata, {name: getattr(fit, name) for name in ("K", "B", "M")})
    return "\n".join(lines)

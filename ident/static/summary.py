"""The static fit's text summary, in the spirit of statsmodels' ``summary()``."""

from __future__ import annotations

import numpy as np

from ..inference import format_p, heteronymous_flag
from ..text import ENTRY_NAMES, ellipse_lines, posture_text

__all__ = ["static_summary"]


def _static_p_text(fit, p) -> str:
    """'p = 0.012 (t, df = 11.2)', or with the robust fit's exact reference 'p = 0.012 (exact CR2 reference;
    Bell-McCaffrey df 11.2)' ('p <= 1e-06' at the reference's floor)."""
    if fit.reference is None:
        return f"{format_p(p)} (t, df = {fit.curl_df:.1f})"
    from ..exact import P_FLOOR

    shown = f"p <= {P_FLOOR:g}" if p is not None and p <= P_FLOOR else format_p(p)
    return f"{shown} (exact CR2 reference; Bell-McCaffrey df {fit.curl_df:.1f})"


def static_summary(fit, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
    k = fit.stiffness
    m = fit.means
    amps = np.hypot(*m.displacement.T)
    dirs = {round(float(np.degrees(np.arctan2(y, x))) / 5.0) * 5 % 360 for x, y in m.displacement}
    head = f"springlike static fit ({fit.variant}): {fit.source}"
    who = posture_text(fit.metadata)
    lines = [head + (f"   {who}" if who else "")]
    lines.append(
        f"{fit.n_epochs} epochs in {len(dirs)} directions, {1e3 * float(np.median(amps)):.1f} mm; "
        f"baseline {m.baseline_window:g} s, hold window {float(np.median(m.hold_windows)):.3g} s"
    )
    lines.append("")
    ci = fit.conf_int(alpha)
    level = f"{100 * (1 - alpha):g}% CI"
    lines.append(f"Endpoint stiffness K (N/m)   estimate   std err   {level:>14}")
    for name, i, j in ENTRY_NAMES:
        lines.append(
            f"  {name}                     {fit.params[i, j]:9.1f} {fit.K_se[i, j]:9.2f}   "
            f"[{ci[i, j, 0]:7.1f}, {ci[i, j, 1]:7.1f}]"
        )
    lines.append("")
    lines += ellipse_lines(k)
    p, (lo, hi) = fit.curl_test(alpha)
    if fit.variant == "symmetric":
        lines.append("Curl part Ka          constrained to zero (symmetric fit); fit unconstrained to test it")
    else:
        lines.append(
            f"Curl part Ka          ka = {k.ka:.2f} N/m, curl = {k.curl:.2f} +/- {fit.curl_se:.2f} N/m, "
            f"{_static_p_text(fit, p)}, {level} [{lo:.2f}, {hi:.2f}]"
        )
    lines.append(f"  ||Ka||/||Ks|| = {k.antisym_ratio:.3g}")
    flagged = heteronymous_flag(p, k.antisym_ratio, alpha=alpha, min_ratio=min_ratio)
    if flagged:
        verdict = f"FLAGGED (p < alpha = {alpha:g} and ratio >= min_ratio = {min_ratio:g})"
    elif p is None:
        verdict = "not tested (symmetric fit)"
    elif not p < alpha:
        verdict = f"not flagged ({format_p(p)} >= alpha = {alpha:g})"
    else:
        verdict = f"not flagged (ratio {k.antisym_ratio:.3g} < min_ratio = {min_ratio:g})"
    lines.append(f"Heteronymous feedback: {verdict}")
    truth = fit.metadata.get("truth") if isinstance(fit.metadata.get("truth"), dict) else None
    if truth and "K" in truth:
        kt = np.asarray(truth["K"], dtype=float)
        if kt.shape == (2, 2):
            z = np.abs(fit.params - kt) / np.where(fit.K_se > 0, fit.K_se, np.nan)
            lines.append("")
            lines.append(
                "Ground truth (synthetic): K = [[{:.1f}, {:.1f}], [{:.1f}, {:.1f}]] N/m; ".format(*kt.ravel())
                + f"largest |error| = {np.nanmax(z):.2f} std err"
            )
    return "\n".join(lines)

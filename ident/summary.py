"""Text summaries of fits, in the spirit of statsmodels' ``summary()``."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .inference import format_p, heteronymous_flag

if TYPE_CHECKING:
    from .static import StaticFit

__all__ = ["static_summary", "dynamic_summary", "posture_text"]

_NAMES = (("Kxx", 0, 0), ("Kxy", 0, 1), ("Kyx", 1, 0), ("Kyy", 1, 1))


def _ellipse_lines(k) -> list[str]:
    l1, l2 = k.eigenvalues
    e = k.ellipse
    return [f"Spring-like part Ks   eigenvalues {l1:.1f}, {l2:.1f} N/m",
            f"  ellipse size {e.size:.3g} (N/m)^2, shape {e.shape:.3g}, orientation {e.orientation_deg:.1f} deg"]


def posture_text(metadata: dict) -> str:
    """'subject S01, posture q = (45.0, 90.0) deg' from whatever the metadata holds."""
    parts = []
    if metadata.get("subject"):
        parts.append(f"subject {metadata['subject']}")
    posture = metadata.get("posture")
    if isinstance(posture, dict):
        if isinstance(posture.get("q_deg"), (list, tuple)):
            parts.append("posture q = (" + ", ".join(f"{float(v):.1f}" for v in posture["q_deg"]) + ") deg")
        elif {"x", "y"} <= set(posture):
            parts.append(f"posture x = ({float(posture['x']):.3f}, {float(posture['y']):.3f}) m")
    return ", ".join(parts)


def _static_p_text(fit, p) -> str:
    """'p = 0.012 (t, df = 11.2)', or with the robust fit's exact reference 'p = 0.012 (exact CR2 reference;
    Bell-McCaffrey df 11.2)' ('p <= 1e-06' at the reference's floor)."""
    if fit.reference is None:
        return f"{format_p(p)} (t, df = {fit.curl_df:.1f})"
    from .exact import P_FLOOR

    shown = f"p <= {P_FLOOR:g}" if p is not None and p <= P_FLOOR else format_p(p)
    return f"{shown} (exact CR2 reference; Bell-McCaffrey df {fit.curl_df:.1f})"


def static_summary(fit: "StaticFit", *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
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
    for name, i, j in _NAMES:
        lines.append(
            f"  {name}                     {fit.params[i, j]:9.1f} {fit.K_se[i, j]:9.2f}   "
            f"[{ci[i, j, 0]:7.1f}, {ci[i, j, 1]:7.1f}]"
        )
    lines.append("")
    lines += _ellipse_lines(k)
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


def _matrix_rows(title: str, symbol: str, est, se, ci, unit: str, level: str) -> list[str]:
    rows = [f"{title} {symbol} ({unit})".ljust(29) + f"estimate   std err   {level:>14}"]
    for label, i, j in _NAMES:
        lab = symbol + label[1:]
        rows.append(f"  {lab:<24} {est[i, j]:11.3f} {se[i, j]:9.3f}   [{ci[i, j, 0]:9.3f}, {ci[i, j, 1]:9.3f}]")
    return rows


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
        lines += _matrix_rows(title, name, getattr(fit, name), getattr(fit, f"{name}_se"), ci[name], unit, level)
    lines.append("")
    lines += _ellipse_lines(k)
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

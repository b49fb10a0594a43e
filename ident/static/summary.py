"""The static fit's text summary, in the spirit of statsmodels' ``summary()``."""

from __future__ import annotations

import numpy as np

from ..text import curl_lines, ellipse_lines, entry_names, posture_text, units_of

__all__ = ["static_summary"]


def _static_how(fit, p) -> str:
    """The curl test's reference: 't, df = 11.2', or with the robust fit's exact reference 'exact CR2
    reference; Bell-McCaffrey df 11.2' (with 'p at the reference's floor' when p is there); in space the
    joint test's reference."""
    if fit.dof == 3:
        if fit.wald is not None:
            return f"Wald, reference simulated under the working model ({fit.wald.draws.size} draws)"
        return "F(3, n - 3)"
    if fit.reference is None:
        return f"t, df = {fit.curl_df:.1f}"
    from ..exact import P_FLOOR

    floor = f"; p at the reference's floor {P_FLOOR:g}" if p is not None and p <= P_FLOOR else ""
    return f"exact CR2 reference; Bell-McCaffrey df {fit.curl_df:.1f}{floor}"


def static_summary(fit, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
    k = fit.stiffness
    m = fit.means
    u = units_of(fit.metadata)
    amps = np.linalg.norm(m.displacement, axis=1)
    head = f"springlike static fit ({fit.variant}): {fit.source}"
    who = posture_text(fit.metadata)
    lines = [head + (f"   {who}" if who else "")]
    lines.append(
        f"{fit.n_epochs} epochs in {_n_directions(m.displacement)} directions, "
        f"{u['scale'] * float(np.median(amps)):.1f} {u['small']}; "
        f"baseline {m.baseline_window:g} s, hold window {float(np.median(m.hold_windows)):.3g} s"
    )
    lines.append("")
    ci = fit.conf_int(alpha)
    level = f"{100 * (1 - alpha):g}% CI"
    title = {1: "Joint stiffness" if u["K"] == "N m/rad" else "Stiffness", 2: "Endpoint stiffness",
             3: "Endpoint stiffness"}[k.dof]
    lines.append(f"{title} K ({u['K']})".ljust(29) + f"estimate   std err   {level:>14}")
    for name, i, j in entry_names(k.dof):
        lines.append(
            f"  {name:<24} {fit.params[i, j]:9.1f} {fit.K_se[i, j]:9.2f}   "
            f"[{ci[i, j, 0]:7.1f}, {ci[i, j, 1]:7.1f}]"
        )
    lines.append("")
    lines += ellipse_lines(k, u["K"])
    p, curl_ci = fit.curl_test(alpha)
    lines += curl_lines(k, p, curl_ci, fit.curl_se, u["K"], level, _static_how(fit, p) if k.dof > 1 else "",
                        alpha=alpha, min_ratio=min_ratio, symmetric=fit.variant == "symmetric")
    truth = fit.metadata.get("truth") if isinstance(fit.metadata.get("truth"), dict) else None
    if truth and "K" in truth:
        kt = np.asarray(truth["K"], dtype=float)
        if kt.shape == fit.params.shape:
            z = np.abs(fit.params - kt) / np.where(fit.K_se > 0, fit.K_se, np.nan)
            rows = ", ".join("[" + ", ".join(f"{v:.1f}" for v in row) + "]" for row in kt)
            lines.append("")
            lines.append(f"Ground truth (synthetic): K = [{rows}] {u['K']}; largest |error| = {np.nanmax(z):.2f} std err")
    return "\n".join(lines)


def _n_directions(displacement) -> int:
    """The number of distinct directions (to 5 degrees) of the epochs' displacements."""
    u = displacement / np.maximum(np.linalg.norm(displacement, axis=1, keepdims=True), 1e-300)
    if u.shape[1] == 1:
        return len(set(np.sign(u[:, 0]).tolist()))
    if u.shape[1] == 2:
        return len({round(float(np.degrees(np.arctan2(y, x))) / 5.0) * 5 % 360 for x, y in u})
    kept: list = []
    for v in u:
        if all(float(v @ w) < np.cos(np.radians(5.0)) for w in kept):
            kept.append(v)
    return len(kept)

"""Fitting one recording by name of method, and the HTML page of one fit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ident.text import units_of
from ident import posture_from_metadata

from .html import render_fit_page
from .plots import plot_pincushion, plot_potential, plot_stiffness_ellipse
from .plots_space import plot_joint_stiffness, plot_stiffness_ellipsoid
from .plots_impedance import plot_frf, plot_irf
from .plots_limb import plot_cascade, plot_delay_profile, plot_postures, plot_residuals, plot_stiffness_timecourse

__all__ = ["fit_figures", "write_fit_report"]


def _k_interval(fit, alpha: float):
    """The (1 - alpha) interval of a 1x1 K from the fit's own `conf_int`, or None when it has none."""
    conf = getattr(fit, "conf_int", None)
    if conf is None:
        return None
    ci = conf(alpha)
    ci = ci.get("K") if isinstance(ci, dict) else ci
    if ci is None:
        return None
    ci = np.asarray(ci, dtype=float)
    return (float(ci[0, 0, 0]), float(ci[0, 0, 1])) if ci.ndim == 3 else None


def fit_figures(fit, *, alpha: float = 0.05) -> list[tuple[str, Figure]]:
    """The figures of a fit's page, with captions."""
    k = fit.stiffness
    figs: list[tuple[str, Figure]] = []
    if fit.method == "timevarying":
        truth = (fit.metadata.get("truth") or {}).get("K_t") if isinstance(fit.metadata.get("truth"), dict) else None
        figs.append(("K(t) with 95% bands", plot_stiffness_timecourse(fit, alpha=alpha, truth=truth)))
    ci = None
    if hasattr(fit, "curl_test"):
        p, ci = fit.curl_test(alpha)
    units = units_of(fit.metadata)
    level = f"{100 * (1 - alpha):g}%"
    if k.dof == 1:
        k_ci = _k_interval(fit, alpha)
        figs.append((f"Stiffness: the torque-angle line T = -K d with its {level} interval (one joint: no curl, no "
                     "ellipse)", plot_joint_stiffness(k, ci=k_ci, units=units, level=level)))
    elif k.dof == 3:
        figs.append(("Stiffness ellipsoid (the image of the unit sphere under Ks) in the x-y, x-z and y-z projections, "
                     "with the curl vector", plot_stiffness_ellipsoid(k, unit=units["K"])))
    else:
        caption = "Stiffness ellipse (image of the unit circle under Ks) and the curl part"
        if ci is not None and ci[0] == ci[0]:
            caption += f"; curl {level} CI [{ci[0]:.3g}, {ci[1]:.3g}] N/m"
        figs.append((caption, plot_stiffness_ellipse(k, curl_ci=ci)))
        for part in ("K", "Ks", "Ka"):
            figs.append((f"Pincushion diagram of {part}", plot_pincushion(k, part=part)))
        extent = 0.01
        figs.append(("Potential of Ks over +/- 10 mm (isopotential ellipses)", plot_potential(k, extent=extent)))
    found = posture_from_metadata(fit.metadata)
    if found is not None:
        chain, q = found
        figs.append(("Stiffness ellipse on the arm at the recorded posture", plot_postures(chain, [q], [k])))
    if fit.method == "static":
        figs.append(("Residual diagnostics", plot_residuals(fit)))
    if fit.method == "frf":
        figs.insert(0, (f"Impedance Z(jw) = -F(jw) D(jw)^-1 ({fit.instrument} instrument): magnitude and phase of each "
                        f"element with {100 * (1 - alpha):g}% bands and the fitted K, B, M model (dashed), and each "
                        "force row's multiple coherence; the fitting band is shaded", plot_frf(fit, alpha=alpha)))
    if fit.method == "irf":
        figs.insert(0, (f"Two-sided impulse response of the impedance with {100 * (1 - alpha):g}% bounds",
                        plot_irf(fit, alpha=alpha)))
    if fit.method == "cascade":
        figs.insert(0, ("The two pathways: stiffness ellipses and curls, and force impulse responses (filtered at the "
                        f"fit's {fit.cutoff:g} Hz cutoff)", plot_cascade(fit, alpha=alpha)))
        if not fit.delay_given:
            figs.insert(1, ("The reflex delay's profile likelihood: the delays within 2 log-likelihood units of the "
                            "maximum are plausible; the shaded interval is the delay's", plot_delay_profile(fit)))
    return figs


def write_fit_report(fit, out: str | Path, *, alpha: float = 0.05, min_ratio: float = 0.05, force: bool = False) -> Path:
    """Write DIR/report.html for one fit (atomically)."""
    from protocols import write_text

    out = Path(out)
    html = render_fit_page(source=fit.source, method=fit.method, subject=fit.metadata.get("subject"),
                           summary=fit.summary(alpha=alpha, min_ratio=min_ratio),
                           figures=fit_figures(fit, alpha=alpha))
    return write_text(out / "report.html", html, force=force)

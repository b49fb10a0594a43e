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

__all__ = ["fit_figures", "primary_figure", "recording_detail", "write_fit_report"]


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


def _stiffness_figure(fit, *, alpha: float, ci=None) -> tuple[str, Figure]:
    """The stiffness itself: a joint's torque-angle line, the plane's ellipse, space's ellipsoid."""
    k = fit.stiffness
    units = units_of(fit.metadata)
    level = f"{100 * (1 - alpha):g}%"
    if k.dof == 1:
        k_ci = _k_interval(fit, alpha)
        return (f"Stiffness: the torque-angle line T = -K d with its {level} interval (one joint: no curl, no "
                "ellipse)", plot_joint_stiffness(k, ci=k_ci, units=units, level=level))
    if k.dof == 3:
        return ("Stiffness ellipsoid (the image of the unit sphere under Ks) in the x-y, x-z and y-z projections, "
                "with the curl vector", plot_stiffness_ellipsoid(k, unit=units["K"]))
    caption = "Stiffness ellipse (image of the unit circle under Ks) and the curl part"
    if ci is not None and ci[0] == ci[0]:
        caption += f"; curl {level} CI [{ci[0]:.3g}, {ci[1]:.3g}] N/m"
    return caption, plot_stiffness_ellipse(k, curl_ci=ci)


def _curl_ci(fit, alpha: float):
    return fit.curl_test(alpha)[1] if hasattr(fit, "curl_test") else None


def primary_figure(fit, *, alpha: float = 0.05) -> tuple[str, Figure]:
    """The one figure that shows a fit (with its caption): the impedance's Bode plots for frf, the impulse
    response for irf, the two pathways for cascade, K(t) for a time-varying fit, else the stiffness (a
    joint's line, the plane's ellipse, space's ellipsoid). A study's page per recording shows it."""
    level = f"{100 * (1 - alpha):g}%"
    if fit.method == "frf":
        return (f"Impedance Z(jw) = -F(jw) D(jw)^-1 ({fit.instrument} instrument): magnitude and phase of each "
                f"element with {level} bands and the fitted K, B, M model (dashed), and each force row's multiple "
                "coherence; the fitting band is shaded", plot_frf(fit, alpha=alpha))
    if fit.method == "irf":
        return f"Two-sided impulse response of the impedance with {level} bounds", plot_irf(fit, alpha=alpha)
    if fit.method == "cascade":
        return ("The two pathways: stiffness ellipses and curls, and force impulse responses (filtered at the "
                f"fit's {fit.cutoff:g} Hz cutoff)", plot_cascade(fit, alpha=alpha))
    if fit.method == "timevarying":
        truth = (fit.metadata.get("truth") or {}).get("K_t") if isinstance(fit.metadata.get("truth"), dict) else None
        return f"K(t) with {level} bands", plot_stiffness_timecourse(fit, alpha=alpha, truth=truth)
    return _stiffness_figure(fit, alpha=alpha, ci=_curl_ci(fit, alpha))


def fit_figures(fit, *, alpha: float = 0.05) -> list[tuple[str, Figure]]:
    """The figures of a fit's page, with captions: `primary_figure` first."""
    k = fit.stiffness
    figs: list[tuple[str, Figure]] = [primary_figure(fit, alpha=alpha)]
    if fit.method == "cascade" and not fit.delay_given:
        figs.append(("The reflex delay's profile likelihood: the delays within 2 log-likelihood units of the "
                     "maximum are plausible; the shaded interval is the delay's", plot_delay_profile(fit)))
    if fit.method in ("frf", "irf", "cascade", "timevarying"):  # the stiffness after the method's own figure
        figs.append(_stiffness_figure(fit, alpha=alpha, ci=_curl_ci(fit, alpha)))
    if k.dof == 2:
        for part in ("K", "Ks", "Ka"):
            figs.append((f"Pincushion diagram of {part}", plot_pincushion(k, part=part)))
        figs.append(("Potential of Ks over +/- 10 mm (isopotential ellipses)", plot_potential(k, extent=0.01)))
    found = posture_from_metadata(fit.metadata)
    if found is not None:
        chain, q = found
        figs.append(("Stiffness ellipse on the arm at the recorded posture", plot_postures(chain, [q], [k])))
    if fit.method == "static":
        figs.append(("Residual diagnostics", plot_residuals(fit)))
    return figs


def write_fit_report(fit, out: str | Path, *, alpha: float = 0.05, min_ratio: float = 0.05, force: bool = False) -> Path:
    """Write DIR/report.html for one fit (atomically)."""
    from protocols import write_text

    out = Path(out)
    html = render_fit_page(source=fit.source, method=fit.method, subject=fit.metadata.get("subject"),
                           summary=fit.summary(alpha=alpha, min_ratio=min_ratio),
                           figures=fit_figures(fit, alpha=alpha))
    return write_text(out / "report.html", html, force=force)


def _intervals(fit, name: str, alpha: float, dof: int):
    """The (d, d, 2) interval of the fit's matrix `name` from its `conf_int`, or None when it has none."""
    conf = getattr(fit, "conf_int", None)
    if conf is None:
        return None
    ci = conf(alpha)
    ci = ci.get(name) if isinstance(ci, dict) else (ci if name == "K" else None)
    if ci is None:
        return None
    ci = np.asarray(ci, dtype=float)
    return ci if ci.shape == (dof, dof, 2) else None


def recording_detail(fit, d: dict, *, alpha: float = 0.05, min_ratio: float = 0.05, dpi: int = 72) -> dict:
    """What a study's page of one recording shows, made where the fit is (a batch's worker) as JSON values:
    its `primary_figure` as a PNG data URI at `dpi` (``figure``, ``caption``), its K (and B, M where the
    method has them) entry by entry with the standard error and the (1 - alpha) interval where the fit has
    one (``parameters``), and the summary `fit` prints (``summary``). `d` is the fit's ``to_dict()``."""
    from ident.frames import matrix_entries

    from .html import figure_data_uri

    dof = fit.stiffness.dof
    units = units_of(fit.metadata)
    parameters = []
    for name in ("K", "B", "M"):
        value, se = d.get(name), d.get(f"{name}_se")
        if not isinstance(value, list):
            continue
        value = np.asarray(value, dtype=float)
        se = np.asarray(se, dtype=float) if isinstance(se, list) else None
        ci = _intervals(fit, name, alpha, dof)
        entries = [{"entry": c, "estimate": float(value[i, j]), "se": None if se is None else float(se[i, j]),
                    "ci": None if ci is None else [float(ci[i, j, 0]), float(ci[i, j, 1])]}
                   for c, i, j in matrix_entries(name) if i < dof and j < dof]
        parameters.append({"name": name, "unit": units[name], "entries": entries})
    caption, fig = primary_figure(fit, alpha=alpha)
    return {"figure": figure_data_uri(fig, dpi=dpi), "caption": caption, "parameters": parameters,
            "level": f"{100 * (1 - alpha):g}%", "summary": fit.summary(alpha=alpha, min_ratio=min_ratio)}

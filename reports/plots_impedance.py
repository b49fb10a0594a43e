"""Figures of the nonparametric fits: the 2x2 frequency response and the 2x2 impulse response."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["plot_frf", "plot_irf", "plot_compact", "model_impedance"]

_AXES = "xy"


def model_impedance(fit, f_hz: np.ndarray) -> np.ndarray:
    """Z(jw) = K + jw B - w^2 M of the fit's parameters at `f_hz`, shape (n_f, 2, 2)."""
    w = 2 * np.pi * np.asarray(f_hz, dtype=float)[:, None, None]
    K, B, M = (np.asarray(getattr(fit, name), dtype=float) for name in ("K", "B", "M"))
    return K + 1j * w * B - w**2 * M


def plot_frf(fit, *, alpha: float = 0.05) -> Figure:
    """The field's standard figure of a 2x2 impedance: |Z| and phase of each element against frequency,
    with the (1 - alpha) bands and the fitted K, B, M model, and each force row's multiple coherence below.

    The fitting band is shaded; frequencies are log-scaled and shown up to twice the band's upper edge
    (above the perturbation's bandwidth the estimate is noise). A band reaching zero is drawn down to
    a tenth of the smallest estimate, the bottom of the log axis.
    """
    f = np.asarray(fit.frequencies_hz, dtype=float)
    keep = (f > 0) & (f <= 2 * fit.band_hz[1])
    f, Z = f[keep], fit.impedance[keep]
    lo, hi = (b[keep] for b in fit.bands(alpha))
    floor = 0.1 * np.abs(Z).min(axis=0)
    lo = np.maximum(lo, floor)
    model = model_impedance(fit, f)
    fig = Figure(figsize=(9.5, 11.0), layout="constrained")
    grid = fig.add_gridspec(5, 2, height_ratios=[1.3, 0.8, 1.3, 0.8, 0.9])
    band = tuple(fit.band_hz)
    level = f"{100 * (1 - alpha):g}%"
    for i in range(2):
        for j in range(2):
            mag = fig.add_subplot(grid[2 * i, j])
            mag.fill_between(f, lo[:, i, j], hi[:, i, j], color="C0", alpha=0.25, lw=0,
                             label=f"{level} band")
            mag.loglog(f, np.abs(Z[:, i, j]), color="C0", lw=1, label="estimate")
            mag.loglog(f, np.abs(model[:, i, j]), color="C3", lw=1.2, ls="--", label="K, B, M fit")
            mag.axvspan(*band, color="0.9", zorder=-1)
            mag.set_title(f"Z{_AXES[i]}{_AXES[j]}: F{_AXES[i]} against d{_AXES[j]}", fontsize=9)
            mag.set_ylabel("|Z| (N/m)")
            phase = fig.add_subplot(grid[2 * i + 1, j], sharex=mag)
            phase.semilogx(f, np.angle(Z[:, i, j], deg=True), color="C0", lw=1)
            phase.semilogx(f, np.angle(model[:, i, j], deg=True), color="C3", lw=1.2, ls="--")
            phase.axvspan(*band, color="0.9", zorder=-1)
            phase.set_ylim(-180, 180)
            phase.set_yticks([-180, -90, 0, 90, 180])
            phase.set_ylabel("phase (deg)")
            if i == 0 and j == 0:
                mag.legend(fontsize=7, loc="best")
    coh = fig.add_subplot(grid[4, :])
    for k in range(2):
        coh.semilogx(f, fit.coherence[keep][:, k], lw=1, label=f"F{_AXES[k]} row")
    coh.axvspan(*band, color="0.9", zorder=-1, label=f"fitting band {band[0]:g}-{band[1]:g} Hz")
    coh.set_ylim(0, 1.02)
    coh.set_xlabel("frequency (Hz)")
    coh.set_ylabel("multiple coherence")
    coh.legend(fontsize=7, loc="lower left")
    return fig


def plot_irf(fit, *, alpha: float = 0.05) -> Figure:
    """The 2x2 two-sided impulse response of the impedance, h[:, i, j] (force i per unit displacement j),
    with its (1 - alpha) bounds, one panel per element."""
    lags_ms = 1e3 * np.asarray(fit.lags_s, dtype=float)
    lo, hi = fit.bounds(alpha)
    fig = Figure(figsize=(9.0, 6.5), layout="constrained")
    for i in range(2):
        for j in range(2):
            ax = fig.add_subplot(2, 2, 2 * i + j + 1)
            ax.fill_between(lags_ms, lo[:, i, j], hi[:, i, j], color="C0", alpha=0.25, lw=0,
                            label=f"{100 * (1 - alpha):g}% bounds")
            ax.plot(lags_ms, fit.h[:, i, j], color="C0", lw=1, label="IRF")
            ax.axhline(0, color="0.6", lw=0.8)
            ax.axvline(0, color="0.6", lw=0.8, ls=":")
            ax.set_title(f"h{_AXES[i]}{_AXES[j]}: F{_AXES[i]} per unit d{_AXES[j]} impulse", fontsize=9)
            ax.set_xlabel("lag (ms)")
            ax.set_ylabel("N / (m s)")
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.suptitle(f"Impulse response, rank {fit.rank} by MDL; VAF {fit.vaf:.1f} %", fontsize=10)
    return fig


def plot_compact(fit, ax) -> None:
    """A batch-table thumbnail: |Zxx|, |Zyy| and their model (frf), or hxx, hyy (irf)."""
    if fit.method == "frf":
        f = np.asarray(fit.frequencies_hz, dtype=float)
        keep = f > 0
        model = model_impedance(fit, f[keep])
        for k in range(2):
            ax.loglog(f[keep], np.abs(fit.impedance[keep, k, k]), color=f"C{k}", lw=0.8)
            ax.loglog(f[keep], np.abs(model[:, k, k]), color=f"C{k}", lw=0.8, ls="--")
        ax.set_xlabel("Hz", fontsize=6)
    else:
        for k in range(2):
            ax.plot(1e3 * fit.lags_s, fit.h[:, k, k], color=f"C{k}", lw=0.8)
        ax.set_xlabel("ms", fontsize=6)
    ax.tick_params(labelsize=5)

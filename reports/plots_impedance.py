"""Figures of the nonparametric fits in d = 1, 2 or 3 coordinates: the d x d frequency response (one Bode
plot for a joint) and the d x d impulse response.

Units follow the fit's coordinates (`ident.text.units_of`): N/m and N / (m s) at the end point, N m/rad and
N m / (rad s) for a joint. The axes are made in a fixed order so that tests and callers can find them:
`plot_frf` makes, row by row, element (i, j)'s magnitude then its phase (axes 2 (d i + j) and 2 (d i + j) + 1)
and the coherence last; `plot_irf` one panel per element, row by row.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ident.text import units_of
from protocols.recording import AXES

from .plots import PALETTE, colour

__all__ = ["plot_frf", "plot_irf", "plot_compact", "model_impedance"]

_AXES = "".join(AXES)  # "xyz": element (i, j) is force axis i against displacement axis j


def _n_coordinates(fit) -> int:
    return int(np.shape(fit.K)[0])


def _units(fit) -> dict:
    """The fit's units: from its coordinates, or its metadata's."""
    coords = getattr(fit, "coordinates", None)
    return units_of(coords if coords else getattr(fit, "metadata", None) or "endpoint")


def _names(u: dict) -> tuple[str, str]:
    """(force, displacement) words for one coordinate: torque and angle for a joint, force and displacement."""
    return ("torque", "angle") if u["position"] == "rad" else ("force", "displacement")


def _row(i: int, d: int, u: dict) -> str:
    """A force row's name: 'Fx', ..., or 'torque' / 'force' for one coordinate."""
    return _names(u)[0] if d == 1 else f"F{_AXES[i]}"


def model_impedance(fit, f_hz: np.ndarray) -> np.ndarray:
    """Z(jw) = K + jw B - w^2 M of the fit's parameters at `f_hz`, shape (n_f, d, d)."""
    w = 2 * np.pi * np.asarray(f_hz, dtype=float)[:, None, None]
    K, B, M = (np.atleast_2d(np.asarray(getattr(fit, name), dtype=float)) for name in ("K", "B", "M"))
    return K + 1j * w * B - w**2 * M


def _unwrapped_deg(z: np.ndarray) -> np.ndarray:
    """The phase of z along frequency, unwrapped, in degrees; shifted by a whole turn so that it starts in
    (-180, 180]."""
    ph = np.unwrap(np.angle(z))
    if ph.size:
        ph = ph - 2 * np.pi * np.round(ph[0] / (2 * np.pi))
    return np.degrees(ph)


def plot_frf(fit, *, alpha: float = 0.05) -> Figure:
    """The field's standard figure of a d x d impedance: |Z| and phase of each element against frequency,
    with the (1 - alpha) bands and the fitted K, B, M model, and each force row's multiple coherence below
    (for one coordinate, a single Bode plot and the ordinary coherence).

    The fitting band is shaded; frequencies are log-scaled and shown up to twice the band's upper edge
    (above the perturbation's bandwidth the estimate is noise). A band reaching zero is drawn down to
    a tenth of the smallest estimate, the bottom of the log axis.
    """
    d = _n_coordinates(fit)
    u = _units(fit)
    f = np.asarray(fit.frequencies_hz, dtype=float)
    keep = (f > 0) & (f <= 2 * fit.band_hz[1])
    f, Z = f[keep], np.asarray(fit.impedance)[keep]
    coherence = np.asarray(fit.coherence).reshape(np.size(fit.frequencies_hz), -1)[keep]
    lo, hi = (b[keep] for b in fit.bands(alpha))
    floor = 0.1 * np.abs(Z).min(axis=0)
    lo = np.maximum(lo, floor)
    model = model_impedance(fit, f)
    width, height = {1: (6.5, 7.5), 2: (9.5, 11.0), 3: (13.0, 15.5)}.get(d, (4.5 * d, 5.2 * d))
    fig = Figure(figsize=(width, height), layout="constrained")
    grid = fig.add_gridspec(2 * d + 1, d, height_ratios=[1.3, 0.8] * d + [0.9])
    band = tuple(fit.band_hz)
    level = f"{100 * (1 - alpha):g}%"
    force, angle = _names(u)
    for i in range(d):
        for j in range(d):
            mag = fig.add_subplot(grid[2 * i, j])
            mag.fill_between(f, lo[:, i, j], hi[:, i, j], color=PALETTE[0], alpha=0.25, lw=0,
                             label=f"{level} band")
            mag.loglog(f, np.abs(Z[:, i, j]), color=PALETTE[0], lw=1, label="estimate")
            mag.loglog(f, np.abs(model[:, i, j]), color=PALETTE[1], lw=1.2, ls="--", label="K, B, M fit")
            mag.axvspan(*band, color="0.9", zorder=-1)
            if d == 1:
                mag.set_title(f"Z = -{force} / {angle} ({u['K']})", fontsize=10)
            else:
                mag.set_title(f"Z{_AXES[i]}{_AXES[j]}: F{_AXES[i]} against d{_AXES[j]}", fontsize=9)
            mag.set_ylabel(f"|Z| ({u['K']})")
            mag.tick_params(labelbottom=False)  # the phase below shares and labels the frequency axis
            phase = fig.add_subplot(grid[2 * i + 1, j], sharex=mag)
            # unwrapped along frequency (an off-diagonal element's phase would jump at +/-180 deg), in deg
            estimate = _unwrapped_deg(Z[:, i, j])
            fitted = _unwrapped_deg(model[:, i, j])
            if estimate.size:  # the model by whole turns onto the estimate (-180 and 180 deg are one phase)
                fitted = fitted + 360.0 * np.round((estimate[0] - fitted[0]) / 360.0)
            phase.semilogx(f, estimate, color=PALETTE[0], lw=1)
            phase.semilogx(f, fitted, color=PALETTE[1], lw=1.2, ls="--")
            phase.axvspan(*band, color="0.9", zorder=-1)
            phase.yaxis.set_major_locator(MaxNLocator(5, steps=[1, 2, 4.5, 9, 10]))
            phase.set_ylabel("phase (deg)")
            phase.set_xlabel("frequency (Hz)")
            if i == 0 and j == 0:
                mag.legend(fontsize=7, loc="best")
    coh = fig.add_subplot(grid[2 * d, :])
    for k in range(d):
        coh.semilogx(f, coherence[:, k], color=colour(k), lw=1, label=f"{_row(k, d, u)} row" if d > 1 else force)
    coh.axvspan(*band, color="0.9", zorder=-1, label=f"fitting band {band[0]:g}-{band[1]:g} Hz")
    coh.set_ylim(0, 1.02)
    coh.set_xlabel("frequency (Hz)")
    coh.set_ylabel("coherence (0-1)" if d == 1 else "multiple coherence (0-1)")
    coh.legend(fontsize=7, loc="lower left")
    return fig


def plot_irf(fit, *, alpha: float = 0.05) -> Figure:
    """The d x d two-sided impulse response of the impedance, h[:, i, j] (force i per unit displacement j),
    with its (1 - alpha) bounds, one panel per element (a single panel for one coordinate)."""
    d = _n_coordinates(fit)
    u = _units(fit)
    lags_ms = 1e3 * np.asarray(fit.lags_s, dtype=float)
    lo, hi = fit.bounds(alpha)
    width, height = {1: (6.0, 4.2), 2: (9.0, 6.5), 3: (12.5, 9.0)}.get(d, (4.2 * d, 3.0 * d))
    fig = Figure(figsize=(width, height), layout="constrained")
    force, angle = _names(u)
    unit = f"{u['force']} / ({u['position']} s)"
    for i in range(d):
        for j in range(d):
            ax = fig.add_subplot(d, d, d * i + j + 1)
            ax.fill_between(lags_ms, lo[:, i, j], hi[:, i, j], color=PALETTE[0], alpha=0.25, lw=0,
                            label=f"{100 * (1 - alpha):g}% bounds")
            ax.plot(lags_ms, fit.h[:, i, j], color=PALETTE[0], lw=1, label="IRF")
            ax.axhline(0, color="0.6", lw=0.8)
            ax.axvline(0, color="0.6", lw=0.8, ls=":")
            if d == 1:
                ax.set_title(f"h: {force} per unit {angle} impulse ({unit})", fontsize=10)
            else:
                ax.set_title(f"h{_AXES[i]}{_AXES[j]}: F{_AXES[i]} per unit d{_AXES[j]} impulse", fontsize=9)
            ax.set_xlabel("lag (ms)")
            ax.set_ylabel(unit)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.suptitle(f"Impulse response, rank {fit.rank} by MDL; VAF {fit.vaf:.1f} %", fontsize=10)
    return fig


def plot_compact(fit, ax) -> None:
    """A batch-table thumbnail: the diagonal |Zkk| and its model (frf), or hkk (irf), k = 1..d."""
    d = _n_coordinates(fit)
    if fit.method == "frf":
        f = np.asarray(fit.frequencies_hz, dtype=float)
        keep = f > 0
        model = model_impedance(fit, f[keep])
        for k in range(d):
            ax.loglog(f[keep], np.abs(fit.impedance[keep, k, k]), color=colour(k), lw=0.8)
            ax.loglog(f[keep], np.abs(model[:, k, k]), color=colour(k), lw=0.8, ls="--")
        ax.set_xlabel("Hz", fontsize=6)
    else:
        for k in range(d):
            ax.plot(1e3 * fit.lags_s, fit.h[:, k, k], color=colour(k), lw=0.8)
        ax.set_xlabel("ms", fontsize=6)
    ax.tick_params(labelsize=5)

"""Figures on the limb: stiffness ellipses across postures drawn on the arm, mobility ellipses,
K(t) with bands, and residual diagnostics. Each takes ``ax=None`` and returns the Figure."""

from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ident.stiffness import Stiffness
from ident.text import units_of
from synthetic.chain import PlanarChain

from .plots import PALETTE, colour, new_axes, plot_stiffness_ellipse

__all__ = ["plot_postures", "plot_mobility", "plot_stiffness_timecourse", "plot_residuals", "plot_cascade",
           "plot_delay_profile"]


def _ellipse_points(matrix: np.ndarray, n: int = 121) -> np.ndarray:
    theta = np.linspace(0, 2 * np.pi, n)
    return np.column_stack([np.cos(theta), np.sin(theta)]) @ matrix.T


def plot_postures(chain: PlanarChain, postures: Sequence, stiffnesses: Sequence, ax: Axes | None = None, *,
                  scale: float | None = None, title: str | None = None) -> Figure:
    """Stiffness ellipses (image of the unit circle under Ks) at the hand, drawn on the arm at each posture.

    `postures` are joint angles (rad); `scale` is metres per N/m (default: the largest ellipse spans 40 %
    of the forearm).
    """
    fig, ax = new_axes(ax, figsize=(6.0, 6.0))
    ks = [s if isinstance(s, Stiffness) else Stiffness(s) for s in stiffnesses]
    if len(ks) != len(postures):
        raise ValueError(f"give one stiffness per posture: {len(postures)} postures, {len(ks)} stiffnesses")
    if scale is None:
        biggest = max(float(k.eigenvalues.max()) for k in ks) or 1.0
        scale = 0.4 * float(chain.lengths[-1]) / biggest
    for i, (q, k) in enumerate(zip(postures, ks)):
        joints = chain.joint_positions(q)
        ax.plot(joints[:, 0], joints[:, 1], "-o", color="0.4", lw=2, ms=4, label="arm" if i == 0 else None)
        pts = joints[-1] + scale * _ellipse_points(k.Ks)
        ax.plot(pts[:, 0], pts[:, 1], color=PALETTE[0], lw=1.5, label="stiffness ellipse" if i == 0 else None)
    ax.plot([0], [0], "ks", ms=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"Stiffness across postures ({scale * 1e3:.2g} mm per N/m)")
    ax.legend(loc="best", fontsize=8)
    return fig


def plot_mobility(chain: PlanarChain, postures: Sequence, ax: Axes | None = None, *, title: str | None = None) -> Figure:
    """Mobility ellipses (Fig. 4B-E): the end-point momenta of equal kinetic energy, axes along W's
    eigenvectors with lengths proportional to the square roots of the apparent masses."""
    fig, ax = new_axes(ax, figsize=(6.0, 6.0))
    reach = float(chain.lengths.sum())
    for i, q in enumerate(postures):
        joints = chain.joint_positions(q)
        w = chain.endpoint_mobility(q)
        vals, vecs = np.linalg.eigh(w)
        axes = vecs @ np.diag(1.0 / np.sqrt(vals)) @ vecs.T  # sqrt of the mass matrix: momentum of unit energy
        pts = joints[-1] + 0.15 * reach / max(1.0 / np.sqrt(vals.min()), 1e-12) * _ellipse_points(axes)
        ax.plot(joints[:, 0], joints[:, 1], "-o", color="0.4", lw=2, ms=4, label="linkage" if i == 0 else None)
        ax.plot(pts[:, 0], pts[:, 1], color=PALETTE[2], lw=1.5, label="mobility ellipse" if i == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or "End-point mobility ellipses")
    ax.legend(loc="best", fontsize=8)
    return fig


def plot_stiffness_timecourse(fit, ax: Axes | None = None, *, alpha: float = 0.05, truth=None,
                              title: str | None = None) -> Figure:
    """K(t) of a time-varying fit with its (1 - alpha) bands; `truth` rows (t, then K row by row) if known."""
    from ident.text import entry_names

    fig, ax = new_axes(ax, figsize=(7.0, 4.0))
    lo, hi = fit.bands(alpha)
    d = fit.K_t.shape[1]
    for c, (name, i, j) in enumerate(entry_names(d)):
        ax.fill_between(fit.t, lo[:, i, j], hi[:, i, j], color=colour(c), alpha=0.25, linewidth=0)
        # past the palette's eight colours (the ninth entry of a 3-D K), dash-dotted
        ax.plot(fit.t, fit.K_t[:, i, j], color=colour(c), lw=1.2, ls="-" if c < len(PALETTE) else "-.", label=name)
        if truth is not None:
            tr = np.asarray(truth, dtype=float)
            ax.plot(tr[:, 0], tr[:, 1 + d * i + j], "--", color=colour(c), lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"stiffness ({units_of(fit.metadata)['K']})")
    ax.set_title(title or f"K(t), {fit.tv_method}, {100 * (1 - alpha):g}% bands" + (" (dashed: truth)" if truth is not None else ""))
    ax.legend(loc="best", fontsize=8, ncol=4)
    return fig


def plot_residuals(fit, fig: Figure | None = None) -> Figure:
    """Residual diagnostics of a static fit: residual force against epoch (time order) and against direction
    (the angle from +x in the plane, the sign of the step for a joint, the azimuth in space)."""
    fig = fig or Figure(figsize=(8.0, 3.5), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    r = fit.residuals
    d = fit.means.displacement
    dof = d.shape[1]
    unit = units_of(fit.metadata)["force"]
    onsets = np.array([e.onset for e in fit.means.epochs])
    if dof == 1:
        direction, what = np.where(d[:, 0] >= 0, 0.0, 180.0), "displacement sign (0: +, 180: -)"
    else:
        direction, what = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360, (
            "displacement direction (deg)" if dof == 2 else "displacement azimuth in x-y (deg)")
    for k in range(dof):
        name = "" if dof == 1 else "xyz"[k]
        ax1.plot(onsets, r[:, k], "o", ms=3, color=colour(k), label=f"F{name}")
        ax2.plot(direction, r[:, k], "o", ms=3, color=colour(k), label=f"F{name}")
    for ax in (ax1, ax2):
        ax.axhline(0, color="0.6", lw=0.8)
        ax.set_ylabel(f"residual force ({unit})")
        ax.legend(fontsize=8)
    ax1.set_xlabel("epoch onset (s)")
    ax2.set_xlabel(what)
    ax1.set_title("Residuals against time")
    ax2.set_title("Residuals against direction")
    return fig


def plot_cascade(fit, *, alpha: float = 0.05) -> Figure:
    """The cascade's two pathways: their stiffnesses side by side (top: ellipses and curls in the plane, the
    torque-angle line for a joint, the ellipsoid's x-y projection in space), and their force impulse
    responses to a unit displacement impulse as the fit sees it, low-passed at its cutoff (below: one panel
    per entry of the d x d; the intrinsic pathway at lag 0, the reflex at its delay, through its low-pass when
    it has one; a rectified reflex's response is the one to a stretching velocity)."""
    from scipy import signal

    from .plots_space import plot_joint_stiffness, plot_stiffness_ellipsoid

    d = fit.dof
    units = units_of(fit.metadata)
    fig = Figure(figsize=(9.0, 3.0 + 2.6 * d), layout="constrained")
    grid = fig.add_gridspec(1 + d, max(d, 2), height_ratios=[1.3] + [1] * d)
    for col, kind in enumerate(("intrinsic", "reflex")):
        ax = fig.add_subplot(grid[0, col])
        K = fit.matrix("K_i" if kind == "intrinsic" else "K_r")
        title = f"{kind} pathway" + (f" (delay {1e3 * fit.delay:.0f} ms)" if kind == "reflex" else "")
        if kind == "reflex" and fit.reflex_lowpass and d == 1:
            lp = fit.reflex_lowpass
            title = (f"reflex pathway: delay {1e3 * fit.delay:.0f} ms, gain {fit.matrix('B_r')[0, 0]:.3g} "
                     f"{units['B']}\nthrough a {lp['corner_hz']:.2g} Hz low-pass (no static stiffness)")
        if d == 1:
            plot_joint_stiffness(Stiffness(K), ax, units=units, title=title)
        elif d == 2:
            c = fit.curl_of(kind, alpha)
            plot_stiffness_ellipse(Stiffness(K), ax, title=title, curl_ci=tuple(c["curl_ci"]),
                                   color=PALETTE[0] if kind == "intrinsic" else PALETTE[3])
        else:
            ax.remove()
            sub = fig.add_subfigure(grid[0, col])
            plot_stiffness_ellipsoid(Stiffness(K), sub, compact=True)
            sub.suptitle(title + " (x-y projection)", fontsize=9)
    rate = fit.rate
    dt = 1.0 / rate
    lags = np.arange(-0.05, max(0.12, fit.delay + 0.05) + (0.4 if fit.reflex_lowpass else 0.0), dt)
    imp = np.zeros(lags.size)
    imp[np.argmin(np.abs(lags))] = 1.0 / dt
    h = signal.sosfiltfilt(signal.butter(2, fit.cutoff, fs=rate, output="sos"), imp)
    hd, hdd = np.gradient(h, dt), np.gradient(np.gradient(h, dt), dt)
    shift = int(round(fit.delay * rate))
    late = lambda z: np.concatenate([np.zeros(shift), z[:-shift]]) if shift else z  # noqa: E731
    reflex_v = late(hd)
    if fit.reflex_lowpass:  # the reflex pathway's own dynamics
        from ident.timedomain.cascade import _second_order

        lp = fit.reflex_lowpass
        reflex_v = _second_order(reflex_v[:, None], lp["corner_hz"], lp["damping"], rate)[:, 0]
    Ki, Bi, M = fit.matrix("K_i"), fit.matrix("B_i"), fit.matrix("M")
    Kr, Br = fit.matrix("K_r"), fit.matrix("B_r")
    names = ("",) if d == 1 else "xyz"
    for i in range(d):
        for j in range(d):
            ax = fig.add_subplot(grid[1 + i, j])
            intrinsic = -(Ki[i, j] * h + Bi[i, j] * hd + M[i, j] * hdd) * dt
            reflex = -(Kr[i, j] * late(h) + Br[i, j] * reflex_v) * dt
            ax.plot(1e3 * lags, intrinsic, color=PALETTE[0], lw=1, label="intrinsic (left axis)")
            ax.set_ylabel(f"intrinsic, {units['force']} / ({units['position']} s)", color=PALETTE[0], fontsize=8)
            ax2 = ax.twinx()  # the reflex is far smaller than the inertial peak: its own scale
            ax2.plot(1e3 * lags, reflex, color=PALETTE[3], lw=1.5, label="reflex (right axis)")
            ax2.set_ylabel(f"reflex, {units['force']} / ({units['position']} s)", color=PALETTE[3], fontsize=8)
            ax.axvline(1e3 * fit.delay, color="0.6", ls=":", lw=0.8)
            ax.set_title(f"F{names[i]} per unit d{names[j]} impulse", fontsize=9)
            ax.set_xlabel("lag (ms)")
            if i == 0 and j == 0:
                ax.legend(handles=ax.get_lines()[:1] + ax2.get_lines(), fontsize=7, loc="upper right")
    return fig


def plot_delay_profile(fit, ax: Axes | None = None) -> Figure:
    """The cascade's reflex-delay profile: the log-likelihood (relative to its maximum) against the delay, the
    fitted delay, its interval (shaded) and the band of delays within `PROFILE_LL_UNITS` of the maximum,
    which the fit calls plausible (several runs of them, or one at an end of the range: not determined)."""
    from ident.timedomain.cascade import PROFILE_LL_UNITS

    fig, ax = new_axes(ax)
    delays, ll = (np.asarray(a, dtype=float) for a in fit.profile)
    finite = np.isfinite(ll)
    rel = ll - np.max(ll[finite])
    ax.plot(1e3 * delays[finite], rel[finite], color=PALETTE[0], lw=1.2, marker=".", ms=3)
    ax.axhline(-PROFILE_LL_UNITS, color="0.5", ls="--", lw=0.8, label=f"{PROFILE_LL_UNITS:g} units below the maximum")
    ax.axvspan(1e3 * fit.delay_ci[0], 1e3 * fit.delay_ci[1], color=PALETTE[3], alpha=0.2, label="delay interval")
    ax.axvline(1e3 * fit.delay, color=PALETTE[3], lw=1.2, label=f"fitted {1e3 * fit.delay:.1f} ms")
    floor = max(float(np.min(rel[finite])), -40.0 * PROFILE_LL_UNITS)
    ax.set_ylim(floor - 1.0, 0.1 * abs(floor) + 1.0)
    ax.set_xlabel("reflex delay (ms)")
    ax.set_ylabel("log-likelihood - maximum (nats)")
    state = "determined" if fit.delay_determined else "NOT determined"
    ax.set_title(f"Reflex delay profile ({state})")
    ax.legend(loc="lower right", fontsize=8)
    return fig

"""Figures of a stiffness of one coordinate (a joint) or three (space), as `plots` draws the plane's.

- One coordinate: the torque (force) against the angle (displacement) that K predicts, T = -K d, with the
  band of its (1 - alpha) interval, over the recording's range.
- Space: the stiffness ellipsoid (the image of the unit sphere under Ks) in three orthogonal projections,
  the x-y, x-z and y-z planes, each with its principal axes projected and the curl vector (Ka's axial
  vector) projected as an arrow. The projection of an ellipsoid {Ks u : |u| = 1} on a coordinate plane is
  the ellipse whose shape matrix is that plane's 2 x 2 block of Ks Ks^T.

Object API only (no pyplot state); every function returns the Figure.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ident.stiffness import Stiffness

from .plots import PALETTE, centred_square

__all__ = ["plot_joint_stiffness", "plot_stiffness_ellipsoid", "plot_stiffness_any"]

_PLANES = ((0, 1), (0, 2), (1, 2))


def plot_joint_stiffness(stiffness: Stiffness, ax: Axes | None = None, *, ci: tuple[float, float] | None = None,
                         span: float = 0.05, units: dict | None = None, compact: bool = False,
                         title: str | None = None, level: str = "95%") -> Figure:
    """The torque-angle (force-displacement) line T = -K d of a 1x1 K over +/- `span`, with the CI band."""
    from .plots import new_axes

    units = units or {"position": "rad", "force": "N m", "K": "N m/rad"}
    fig, ax = new_axes(ax, figsize=(5.0, 4.0))
    k = float(stiffness.K[0, 0])
    d = np.linspace(-span, span, 3)
    if ci is not None and np.all(np.isfinite(ci)):
        lo, hi = sorted(ci)
        ax.fill_between(d, -lo * d, -hi * d, color=PALETTE[0], alpha=0.25, lw=0,
                        label=f"{level} CI [{lo:.3g}, {hi:.3g}] {units['K']}")
    ax.plot(d, -k * d, color=PALETTE[0], lw=2, label=f"K = {k:.3g} {units['K']}")
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    if compact:
        ax.set_xticks([])
        ax.set_yticks([])
        return fig
    ax.set_xlabel(f"displacement ({units['position']})")
    ax.set_ylabel(f"{'torque' if units['force'] == 'N m' else 'force'} ({units['force']})")
    ax.set_title(title or "Stiffness: the elastic torque of a displacement")
    ax.legend(loc="upper right", fontsize=8)
    return fig


def _projected_ellipse(Ks: np.ndarray, plane: tuple[int, int], n: int = 181) -> np.ndarray:
    block = (Ks @ Ks.T)[np.ix_(plane, plane)]
    w, v = np.linalg.eigh(block)
    theta = np.linspace(0.0, 2.0 * np.pi, n)
    circle = np.column_stack([np.cos(theta), np.sin(theta)])
    return circle @ (v * np.sqrt(np.clip(w, 0.0, None))).T


def plot_stiffness_ellipsoid(stiffness: Stiffness, fig: Figure | None = None, *, unit: str = "N/m",
                             compact: bool = False, title: str | None = None) -> Figure:
    """Three orthogonal projections (x-y, x-z, y-z) of the 3-D stiffness ellipsoid with the curl vector."""
    s = stiffness
    fig = fig or Figure(figsize=(11.0, 4.0) if not compact else (2.4, 2.4), layout="constrained")
    planes = _PLANES if not compact else _PLANES[:1]
    axes = [fig.add_subplot(1, len(planes), k + 1) for k in range(len(planes))]
    curl = np.asarray(s.curl, dtype=float)
    lim = 1.15 * max(float(np.abs(s.eigenvalues).max()), float(np.linalg.norm(curl)), 1e-12)
    names = "xyz"
    for ax, plane in zip(axes, planes):
        pts = _projected_ellipse(s.Ks, plane)
        ax.plot(pts[:, 0], pts[:, 1], color=PALETTE[0], lw=2, label="Ks (projected ellipsoid)")
        for lam, vec, style in zip(s.eigenvalues, s.eigenvectors.T, ("-", "--", ":")):
            seg = np.outer([-lam, lam], vec[list(plane)])
            ax.plot(seg[:, 0], seg[:, 1], style, color=PALETTE[0], lw=0.8)
        c = curl[list(plane)]
        if np.linalg.norm(curl) > 0:
            ax.annotate("", xy=(c[0], c[1]), xytext=(0.0, 0.0),
                        arrowprops={"arrowstyle": "-|>", "color": PALETTE[1], "lw": 1.5})
            ax.plot([], [], color=PALETTE[1], lw=1.5, label=f"curl vector (|curl| = {np.linalg.norm(curl):.3g} {unit})")
        centred_square(ax, lim, compact=compact)
        if compact:
            continue
        ax.set_xlabel(f"{names[plane[0]]} ({unit})")
        ax.set_ylabel(f"{names[plane[1]]} ({unit})")
        ax.set_title(f"{names[plane[0]]}-{names[plane[1]]} projection", fontsize=10)
    if not compact:
        ev = s.eigenvalues
        axes[0].legend(loc="upper right", fontsize=7)
        fig.suptitle(title or f"Stiffness ellipsoid: principal stiffnesses {ev[0]:.3g}, {ev[1]:.3g}, {ev[2]:.3g} {unit}",
                     fontsize=11)
    return fig


def plot_stiffness_any(stiffness: Stiffness, ax: Axes | None = None, *, units: dict | None = None,
                       compact: bool = False, ci=None) -> Figure:
    """The stiffness figure of any number of coordinates: a joint's line, the plane's ellipse, space's
    ellipsoid (on `ax`'s figure: its first projection only when `compact`)."""
    from .plots import plot_stiffness_ellipse

    if stiffness.dof == 1:
        return plot_joint_stiffness(stiffness, ax, ci=ci, units=units, compact=compact)
    if stiffness.dof == 2:
        return plot_stiffness_ellipse(stiffness, ax=ax, compact=compact, curl_ci=ci)
    if ax is not None:
        fig = ax.figure
        ax.remove()
        return plot_stiffness_ellipsoid(stiffness, fig, compact=compact, unit=(units or {}).get("K", "N/m"))
    return plot_stiffness_ellipsoid(stiffness, compact=compact, unit=(units or {}).get("K", "N/m"))

"""Figures (matplotlib, object-oriented API: no pyplot state, no ``show()``).

Every function takes ``ax=None`` (a new Figure is made) and returns the Figure.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrowPatch

from ident.stiffness import Stiffness

__all__ = ["plot_stiffness_ellipse"]


def _axes(ax: Axes | None, figsize=(5.0, 5.0)) -> tuple[Figure, Axes]:
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


def plot_stiffness_ellipse(stiffness: Stiffness, ax: Axes | None = None, *, title: str | None = None,
                           curl_ci: tuple[float, float] | None = None, color: str = "C0") -> Figure:
    """Stiffness ellipse of Ks with the curl part as a circle of radius |ka|.

    The ellipse drawn is the image of the unit circle under Ks (axes l1, l2 along
    the eigenvectors, in N/m; its area is the `size`), not the isopotential
    ellipse of eq. 18 (semi-axes proportional to 1/sqrt(l)). The circle's arrow
    shows the sense of rotation of the curl field F = -Ka dx.
    """
    fig, ax = _axes(ax)
    theta = np.linspace(0.0, 2.0 * np.pi, 361)
    unit = np.column_stack([np.cos(theta), np.sin(theta)])
    pts = unit @ stiffness.Ks.T
    ax.plot(pts[:, 0], pts[:, 1], color=color, lw=2, label="Ks (image of the unit circle)")
    for lam, vec, style in zip(stiffness.eigenvalues, stiffness.eigenvectors.T, ("-", "--")):
        seg = np.outer([-lam, lam], vec)
        ax.plot(seg[:, 0], seg[:, 1], style, color=color, lw=0.8)
    ka = stiffness.ka
    if ka != 0.0:
        r = abs(ka)
        ax.add_patch(Circle((0, 0), r, fill=False, color="C3", lw=1.5, label=f"Ka: |ka| = {r:.3g} N/m"))
        # F = -Ka dx at dx = (1, 0) is (0, ka): counter-clockwise when ka > 0
        sense = 1.0 if ka > 0 else -1.0
        start = np.array([r, 0.0])
        end = r * np.array([np.cos(sense * 0.6), np.sin(sense * 0.6)])
        ax.add_patch(FancyArrowPatch(start, end, connectionstyle=f"arc3,rad={0.25 * sense}",
                                     arrowstyle="-|>", mutation_scale=14, color="C3"))
    lim = 1.15 * max(float(np.abs(pts).max()), abs(ka), 1e-12)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    ax.set_xlabel("x (N/m)")
    ax.set_ylabel("y (N/m)")
    e = stiffness.ellipse
    ax.set_title(title or "Endpoint stiffness")
    caption = f"size {e.size:.3g} (N/m)$^2$, shape {e.shape:.3g}, orientation {e.orientation_deg:.1f}$^\\circ$"
    caption += f"\ncurl = {stiffness.curl:.3g} N/m"
    if curl_ci is not None:
        caption += f", 95% CI [{curl_ci[0]:.3g}, {curl_ci[1]:.3g}]"
    ax.text(0.02, 0.02, caption, transform=ax.transAxes, fontsize=8, va="bottom",
            bbox={"facecolor": "white", "alpha": 0.85, "linewidth": 0})
    ax.legend(loc="upper right", fontsize=8)
    return fig

"""Figures of the stiffness itself (matplotlib object API: no pyplot state, no ``show()``).

Every function takes ``ax=None`` (a new Figure is made) and returns the Figure.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrowPatch

from ident.stiffness import Stiffness

__all__ = ["plot_stiffness_ellipse", "plot_pincushion", "plot_potential", "new_axes", "centred_square",
           "plot_ellipses_by_posture", "plot_curl_significance", "PALETTE", "colour", "COLORMAP"]

#: The one palette of every figure (Okabe & Ito 2008, "Color universal design"): eight colours that readers
#: with any of the common colour-vision deficiencies tell apart, in the order they are used: blue (an
#: estimate), vermillion (the curl, a model, a flag), bluish green, orange (a second pathway), sky blue,
#: reddish purple, yellow, black. Frames, zero lines and shaded bands are grey.
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#E69F00", "#56B4E9", "#CC79A7", "#F0E442", "#000000")
#: The colour map of filled and contoured surfaces: perceptually uniform and colour-blind safe.
COLORMAP = "viridis"


def colour(k: int) -> str:
    """The `k`-th colour of `PALETTE` (cycling)."""
    return PALETTE[k % len(PALETTE)]


def centred_square(ax: Axes, lim: float, *, compact: bool = False) -> None:
    """Equal axes over [-lim, lim] with faint zero lines (the frame of an ellipse's plane); `compact` (a
    batch report's thumbnail) drops the ticks."""
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    if compact:
        ax.set_xticks([])
        ax.set_yticks([])


def new_axes(ax: Axes | None = None, *, figsize=(5.0, 5.0), projection: str | None = None) -> tuple[Figure, Axes]:
    """`ax` and its figure, or a new constrained-layout Figure with one Axes."""
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot(projection=projection)



def plot_stiffness_ellipse(stiffness: Stiffness, ax: Axes | None = None, *, title: str | None = None,
                           curl_ci: tuple[float, float] | None = None, color: str = PALETTE[0],
                           compact: bool = False) -> Figure:
    """Stiffness ellipse of Ks with the curl part as a circle of radius |ka|.

    The ellipse drawn is the image of the unit circle under Ks (axes l1, l2 along
    the eigenvectors, in N/m; its area is the `size`), not the isopotential
    ellipse of eq. 18 (semi-axes proportional to 1/sqrt(l)). The circle's arrow
    shows the sense of rotation of the curl field F = -Ka dx. `compact` leaves
    out the legend, caption and labels (for thumbnails).
    """
    fig, ax = new_axes(ax)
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
        ax.add_patch(Circle((0, 0), r, fill=False, color=PALETTE[1], lw=1.5,
                            label=f"Ka: radius |ka| = {r:.3g} N/m (arc: sense only)"))
    lim = 1.15 * max(float(np.abs(pts).max()), abs(ka), 1e-12)
    if ka != 0.0:
        # F = -Ka dx at dx = (1, 0) is (0, ka): counter-clockwise when ka > 0. The sense is drawn as a thick arc
        # with a large head on a circle of at least a third of the frame (a small |ka| would hide it)
        sense = 1.0 if ka > 0 else -1.0
        rho = max(r, lim / 3.0)
        arc = np.linspace(0.25, 1.35, 40) * sense
        ax.plot(rho * np.cos(arc), rho * np.sin(arc), color=PALETTE[1], lw=2.5, solid_capstyle="butt")
        ax.add_patch(FancyArrowPatch(rho * np.array([np.cos(arc[-2]), np.sin(arc[-2])]),
                                     rho * np.array([np.cos(arc[-1]), np.sin(arc[-1])]),
                                     arrowstyle="-|>", mutation_scale=22, color=PALETTE[1], lw=0))
    centred_square(ax, lim, compact=compact)
    if compact:
        return fig
    ax.set_xlabel("x (N/m)")
    ax.set_ylabel("y (N/m)")
    e = stiffness.ellipse
    ax.set_title(title or "Endpoint stiffness")
    if stiffness.definite:
        caption = f"size {e.size:.3g} (N/m)$^2$, shape {e.shape:.3g}, orientation {e.orientation_deg:.1f}$^\\circ$"
    else:  # no ellipse: its "size" and "shape" would be negative
        l1, l2 = stiffness.eigenvalues
        caption = f"Ks indefinite (eigenvalues {l1:.3g}, {l2:.3g} N/m): no stiffness ellipse"
    caption += f"\ncurl = {stiffness.curl:.3g} N/m"
    if curl_ci is not None:
        caption += f", 95% CI [{curl_ci[0]:.3g}, {curl_ci[1]:.3g}]"
    # the caption goes below the x label, outside the data (constrained layout makes room for it)
    ax.annotate(caption, xy=(0.5, 0.0), xycoords=ax.xaxis.label, xytext=(0, -4), textcoords="offset points",
                ha="center", va="top", fontsize=8, annotation_clip=False)
    ax.legend(loc="upper right", fontsize=8)
    return fig


def plot_pincushion(K, ax: Axes | None = None, *, part: str = "K", n: int = 16, title: str | None = None) -> Figure:
    """Pincushion diagram (Hogan 1985, Fig. 2A/B): the force F = -K u drawn from the tip of each unit displacement u.

    Parameters
    ----------
    K : Stiffness or array_like (2, 2)
        N/m. Forces are scaled so that the largest is as long as the unit vectors.
    part : {'K', 'Ks', 'Ka'}
        The whole stiffness, its spring-like part or its curl part.
    n : int
        Number of displacement directions around the circle.
    """
    s = K if isinstance(K, Stiffness) else Stiffness(K)
    if part not in ("K", "Ks", "Ka"):
        raise ValueError(f"invalid value for the 'part' parameter: expected 'K', 'Ks' or 'Ka', but got {part!r}")
    mat = {"K": s.K, "Ks": s.Ks, "Ka": s.Ka}[part]
    fig, ax = new_axes(ax)
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    force = -u @ mat.T
    scale = 1.0 / max(float(np.abs(np.hypot(*force.T)).max()), 1e-300)
    circle = np.linspace(0, 2 * np.pi, 181)
    ax.plot(np.cos(circle), np.sin(circle), color="0.75", lw=0.8)
    ax.quiver(np.zeros(n), np.zeros(n), u[:, 0], u[:, 1], angles="xy", scale_units="xy", scale=1, color="0.6",
              width=0.004, label="displacement")
    ax.quiver(u[:, 0], u[:, 1], force[:, 0] * scale, force[:, 1] * scale, angles="xy", scale_units="xy", scale=1,
              color=PALETTE[1], width=0.006, label=f"force of {part} (scaled)")
    ax.set_aspect("equal")
    ax.set_xlim(-2.2, 2.2)
    ax.set_ylim(-2.2, 2.2)
    ax.set_xlabel("x (unit displacement; force scaled)")
    ax.set_ylabel("y (unit displacement; force scaled)")
    ax.set_title(title or f"Pincushion diagram of {part}")
    ax.legend(loc="lower right", fontsize=8)
    return fig


def plot_potential(K, ax: Axes | None = None, *, extent: float = 1.0, surface: bool = False,
                   title: str | None = None) -> Figure:
    """Potential E = 1/2 dx^T Ks dx (eq. 18, Fig. 2C) as contours (or a 3-D surface) with isopotential ellipses.

    The isopotential ellipses have semi-axes proportional to 1/sqrt(l) along Ks's eigenvectors. `extent` is in
    m; the axes are drawn in mm.
    """
    from matplotlib.ticker import MaxNLocator

    s = K if isinstance(K, Stiffness) else Stiffness(K)
    fig, ax = new_axes(ax, projection="3d" if surface else None)
    g = np.linspace(-extent, extent, 81)
    xx, yy = np.meshgrid(g, g)
    pts = np.stack([xx, yy], axis=-1)
    energy = s.potential(pts)
    xx, yy = 1e3 * xx, 1e3 * yy  # the axes in mm
    if surface:
        ax.plot_surface(xx, yy, energy, cmap=COLORMAP, linewidth=0, antialiased=True, alpha=0.9)
        ax.contour(xx, yy, energy, levels=8, colors="k", linewidths=0.6, offset=0.0)
        ax.set_zlabel("E (J)")
        ax.set_box_aspect(None, zoom=0.8)  # room for the z label inside the figure
        ax.zaxis.set_major_locator(MaxNLocator(4))
    else:
        cs = ax.contour(xx, yy, energy, levels=10, cmap=COLORMAP)
        ax.clabel(cs, fontsize=7, fmt="%.2g")
        ax.set_aspect("equal")
    ax.xaxis.set_major_locator(MaxNLocator(4 if surface else 5))
    ax.yaxis.set_major_locator(MaxNLocator(4 if surface else 5))
    ax.set_xlabel("dx (mm)")
    ax.set_ylabel("dy (mm)")
    ax.set_title(title or "Potential of Ks\n(isopotential ellipses)", fontsize=11)
    return fig


def plot_ellipses_by_posture(rows: list[dict], *, max_panels: int = 6) -> Figure | None:
    """The stiffness ellipses of a batch's plane recordings (the image of the unit circle under each Ks, from the
    rows' Kxx..Kyy), one panel per posture on common axes, coloured by condition; None without such rows.
    Beyond `max_panels` postures the rest are left out (the panel titles say how many)."""
    import math

    plane = [r for r in rows if not r.get("error") and r.get("dof") == 2
             and all(r.get(c) is not None and np.isfinite(float(r[c])) for c in ("Kxx", "Kxy", "Kyx", "Kyy"))]
    if not plane:
        return None
    theta = np.linspace(0.0, 2.0 * np.pi, 181)
    unit = np.column_stack([np.cos(theta), np.sin(theta)])
    by_posture: dict[str, list[tuple[str, np.ndarray]]] = {}  # posture -> [(condition, the image of the circle)]
    for r in plane:
        ks = Stiffness([[float(r["Kxx"]), float(r["Kxy"])], [float(r["Kyx"]), float(r["Kyy"])]]).Ks
        by_posture.setdefault(str(r.get("posture") or "posture not given"), []).append(
            (str(r.get("condition") or ""), unit @ ks.T))
    postures = list(by_posture)[:max_panels]
    conditions = sorted({c for curves in by_posture.values() for c, _ in curves})
    colours = {c: colour(k) for k, c in enumerate(conditions)}
    lim = 1.15 * max(float(np.abs(curve).max()) for curves in by_posture.values() for _, curve in curves)
    cols = min(3, len(postures))
    nrows = math.ceil(len(postures) / cols)
    fig = Figure(figsize=(3.8 * cols, 3.8 * nrows + 0.9), layout="constrained")
    for k, posture in enumerate(postures):
        ax = fig.add_subplot(nrows, cols, k + 1)
        for condition, curve in by_posture[posture]:
            ax.plot(curve[:, 0], curve[:, 1], color=colours[condition], lw=1.0, alpha=0.8)
        centred_square(ax, lim)
        ax.set_xlabel("x (N/m)")
        ax.set_ylabel("y (N/m)")
        ax.set_title(f"{posture}: {len(by_posture[posture])} recording(s)", fontsize=9)
    if len(conditions) > 1 or conditions != [""]:
        from matplotlib.lines import Line2D

        fig.legend([Line2D([], [], color=colours[c]) for c in conditions], [c or "(no condition)" for c in conditions],
                   loc="outside lower center", ncols=min(len(conditions), 4), fontsize=8, title="condition")
    return fig


def plot_curl_significance(rows: list[dict], *, alpha: float = 0.05, min_ratio: float = 0.05,
                           holm: bool = False) -> Figure:
    """A batch's curl effect size (antisym_ratio = ||Ka||_F / ||Ks||_F) against its significance (-log10 of the
    curl p, Holm-adjusted with `holm`), flagged recordings apart; dashed: alpha, dotted: min_ratio."""
    fig, ax = new_axes(figsize=(5.0, 4.0))
    ratio = np.array([r["antisym_ratio"] for r in rows], dtype=float)
    p = np.array([r.get("curl_p_holm" if holm else "curl_p") or np.nan for r in rows], dtype=float)
    flagged = np.array([bool(r.get("flag")) for r in rows], dtype=bool)
    y = -np.log10(np.clip(p, 1e-300, 1.0))
    ax.scatter(ratio[~flagged], y[~flagged], color=PALETTE[0], label="not flagged")
    ax.scatter(ratio[flagged], y[flagged], color=PALETTE[1], marker="D", label="flagged")
    ax.axhline(-np.log10(alpha), color="0.5", ls="--", lw=0.8)
    ax.axvline(min_ratio, color="0.5", ls=":", lw=0.8)
    ax.set_xlabel("antisym_ratio ||Ka|| / ||Ks|| (dimensionless)")
    ax.set_ylabel("-log10(curl p" + (", Holm-adjusted)" if holm else ")"))
    ax.set_title("Curl across the batch")
    ax.legend(fontsize=8)
    return fig

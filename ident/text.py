"""What every fit's text summary shares: the subject and posture line, the units of the coordinates, the
ellipse (or ellipsoid) lines, the curl lines and a matrix table, in 1, 2 or 3 degrees of freedom."""

from __future__ import annotations

import numpy as np

from protocols.recording import AXES

__all__ = ["posture_text", "ellipse_lines", "matrix_rows", "entry_names", "ENTRY_NAMES", "UNITS", "units_of",
           "curl_lines", "truth_lines", "vector_text"]

ENTRY_NAMES = (("Kxx", 0, 0), ("Kxy", 0, 1), ("Kyx", 1, 0), ("Kyy", 1, 1))

#: The units of a summary's quantities in end-point and joint coordinates.
UNITS = {
    "endpoint": {"position": "m", "force": "N", "K": "N/m", "B": "N s/m", "M": "kg", "small": "mm", "scale": 1e3},
    "joint": {"position": "rad", "force": "N m", "K": "N m/rad", "B": "N m s/rad", "M": "kg m^2", "small": "deg",
              "scale": 180.0 / np.pi},
}


def units_of(metadata_or_coordinates) -> dict:
    """`UNITS` of a recording's (or a fit's) metadata, or of 'endpoint' / 'joint'."""
    coords = metadata_or_coordinates
    if isinstance(coords, dict):
        coords = coords.get("coordinates", "endpoint")
    return UNITS.get(coords, UNITS["endpoint"])


def entry_names(dof: int, symbol: str = "K") -> list[tuple[str, int, int]]:
    """(label, i, j) of a d x d matrix's entries, row by row: 'K' for d = 1, 'Kxx', 'Kxy', ... otherwise."""
    if dof == 1:
        return [(symbol, 0, 0)]
    return [(f"{symbol}{AXES[i]}{AXES[j]}", i, j) for i in range(dof) for j in range(dof)]


def vector_text(v, fmt: str = ".2f") -> str:
    return "(" + ", ".join(f"{float(x):{fmt}}" for x in np.ravel(v)) + ")"


#: What a summary says of the curl of a 1x1 K.
ONE_COORDINATE = "One coordinate: no curl to test (a 1x1 K is its own spring-like part)"


def ellipse_lines(k, unit: str = "N/m") -> list[str]:
    """The spring-like part: the ellipse in the plane, the ellipsoid in space, nothing for one coordinate."""
    if k.dof == 1:
        return []
    ev = k.eigenvalues
    lines = []
    if k.dof == 2:
        lines.append(f"Spring-like part Ks   eigenvalues {ev[0]:.1f}, {ev[1]:.1f} {unit}")
        if k.definite:
            e = k.ellipse
            lines.append(f"  ellipse size {e.size:.3g} ({unit})^2, shape {e.shape:.3g}, "
                         f"orientation {e.orientation_deg:.1f} deg")
    else:
        lines.append(f"Spring-like part Ks   principal stiffnesses {ev[0]:.1f}, {ev[1]:.1f}, {ev[2]:.1f} {unit}")
        axes = np.asarray(k.ellipsoid.axes).T
        lines.append("  principal axes (x, y, z): " + ", ".join(vector_text(a, ".2f") for a in axes))
    if not k.definite:
        lines.append("  Ks is not positive definite: the posture is not stable along "
                     f"{'an axis' if (ev <= 0).sum() == 1 else 'several axes'}; there is no "
                     f"{'ellipse' if k.dof == 2 else 'ellipsoid'}")
    return lines


def curl_lines(k, p, ci, se, unit: str, level: str, how: str, *, alpha: float, min_ratio: float,
               symmetric: bool = False) -> list[str]:
    """The curl and its test, the ratio and the heteronymous-feedback verdict (none for one coordinate).

    `how` names the test's reference ('t, df = 11.2', 'z', ...); `ci` is (lo, hi) in the plane and (3, 2) in
    space, where `p` is the joint test of Ka = 0.
    """
    from .inference import format_p, heteronymous_flag

    if k.dof == 1:
        return [ONE_COORDINATE]
    lines = []
    if symmetric:
        lines.append("Curl part Ka          constrained to zero (symmetric fit); fit unconstrained to test it")
    elif k.dof == 2:
        lo, hi = ci
        lines.append(f"Curl part Ka          ka = {k.ka:.2f} {unit}, curl = {k.curl:.2f} +/- {se:.2f} {unit}, "
                     f"{format_p(p)} ({how}), {level} [{lo:.2f}, {hi:.2f}]")
    else:
        ci = np.asarray(ci, dtype=float)
        lines.append(f"Curl part Ka          curl vector = {vector_text(k.curl)} {unit}, "
                     f"std err {vector_text(se)} {unit}")
        lines.append(f"  joint test of Ka = 0 (3 df): {format_p(p)} ({how}); {level} per component "
                     + ", ".join(f"[{lo:.2f}, {hi:.2f}]" for lo, hi in ci))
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
    return lines


def truth_lines(metadata: dict, estimates: dict) -> list[str]:
    """'Ground truth (synthetic) K: [...]; relative error 0.41 %' for each of `estimates` the truth holds."""
    truth = metadata.get("truth") if isinstance(metadata.get("truth"), dict) else None
    if not truth:
        return []
    lines = []
    for name, est in estimates.items():
        if name not in truth:
            continue
        tv = np.asarray(truth[name], dtype=float)
        est = np.asarray(est, dtype=float)
        if tv.shape != est.shape:
            continue
        rel = np.linalg.norm(est - tv) / max(np.linalg.norm(tv), 1e-300)
        lines.append(f"Ground truth (synthetic) {name}: " + np.array2string(tv, precision=3).replace("\n", "")
                     + f"; relative error {100 * rel:.2f} %")
    return [""] + lines if lines else []


def posture_text(metadata: dict) -> str:
    """'subject S01, posture q = (45.0, 90.0) deg' from whatever the metadata holds."""
    parts = []
    if metadata.get("subject"):
        parts.append(f"subject {metadata['subject']}")
    posture = metadata.get("posture")
    if isinstance(posture, dict):
        if isinstance(posture.get("q_deg"), (list, tuple)):
            parts.append("posture q = (" + ", ".join(f"{float(v):.1f}" for v in posture["q_deg"]) + ") deg")
        else:
            axes = [a for a in AXES if isinstance(posture.get(a), (int, float))]
            if axes and axes == list(AXES[: len(axes)]):
                unit = units_of(metadata)["position"]
                values = ", ".join(f"{float(posture[a]):.3f}" for a in axes)
                symbol = "q" if unit == "rad" else "x"
                parts.append(f"posture {symbol} = " + (f"({values})" if len(axes) > 1 else values) + f" {unit}")
    return ", ".join(parts)


def matrix_rows(title: str, symbol: str, est, se, ci, unit: str, level: str) -> list[str]:
    est = np.atleast_2d(est)
    rows = [f"{title} {symbol} ({unit})".ljust(29) + f"estimate   std err   {level:>14}"]
    for lab, i, j in entry_names(est.shape[0], symbol):
        rows.append(f"  {lab:<24} {est[i, j]:11.3f} {se[i, j]:9.3f}   [{ci[i, j, 0]:9.3f}, {ci[i, j, 1]:9.3f}]")
    return rows

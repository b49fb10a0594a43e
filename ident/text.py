"""What every fit's text summary shares: the subject and posture line, the ellipse lines, a matrix table."""

from __future__ import annotations


__all__ = ["posture_text", "ellipse_lines", "matrix_rows", "ENTRY_NAMES"]

ENTRY_NAMES = (("Kxx", 0, 0), ("Kxy", 0, 1), ("Kyx", 1, 0), ("Kyy", 1, 1))


def ellipse_lines(k) -> list[str]:
    l1, l2 = k.eigenvalues
    e = k.ellipse
    return [f"Spring-like part Ks   eigenvalues {l1:.1f}, {l2:.1f} N/m",
            f"  ellipse size {e.size:.3g} (N/m)^2, shape {e.shape:.3g}, orientation {e.orientation_deg:.1f} deg"]


def posture_text(metadata: dict) -> str:
    """'subject S01, posture q = (45.0, 90.0) deg' from whatever the metadata holds."""
    parts = []
    if metadata.get("subject"):
        parts.append(f"subject {metadata['subject']}")
    posture = metadata.get("posture")
    if isinstance(posture, dict):
        if isinstance(posture.get("q_deg"), (list, tuple)):
            parts.append("posture q = (" + ", ".join(f"{float(v):.1f}" for v in posture["q_deg"]) + ") deg")
        elif {"x", "y"} <= set(posture):
            parts.append(f"posture x = ({float(posture['x']):.3f}, {float(posture['y']):.3f}) m")
    return ", ".join(parts)


def matrix_rows(title: str, symbol: str, est, se, ci, unit: str, level: str) -> list[str]:
    rows = [f"{title} {symbol} ({unit})".ljust(29) + f"estimate   std err   {level:>14}"]
    for label, i, j in ENTRY_NAMES:
        lab = symbol + label[1:]
        rows.append(f"  {lab:<24} {est[i, j]:11.3f} {se[i, j]:9.3f}   [{ci[i, j, 0]:9.3f}, {ci[i, j, 1]:9.3f}]")
    return rows

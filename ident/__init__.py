"""springlike.ident: the stiffness value object, estimators and inference.

Uses protocols, and synthetic's mechanics only.
"""

from .inference import format_p, heteronymous_flag, satterthwaite_df, t_test
from .static import VARIANTS, EpochMeans, StaticFit, epoch_means, fit_static
from .stiffness import Ellipse, Stiffness, orientation_deg
from .summary import posture_text, static_summary

__all__ = [
    "Stiffness", "Ellipse", "orientation_deg",
    "fit_static", "StaticFit", "epoch_means", "EpochMeans", "VARIANTS",
    "heteronymous_flag", "satterthwaite_df", "t_test", "format_p",
    "static_summary", "posture_text",
]

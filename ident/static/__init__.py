"""The static (epoch-mean) family: Mussa-Ivaldi's fit, its variants, its summary.

Its inference (the CR2 sandwich and the exact reference) is the core's (`ident.robust`, `ident.exact`).
"""

from .fit import COND_RANK, COND_WARN, COV_TYPES, VARIANTS, EpochMeans, StaticFit, epoch_means, fit_static
from .summary import static_summary

__all__ = ["fit_static", "StaticFit", "epoch_means", "EpochMeans", "VARIANTS", "COV_TYPES", "COND_WARN",
           "COND_RANK", "static_summary"]

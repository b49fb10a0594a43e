"""Experiment design: the predicted precision and power of a protocol for the static and dynamic fits.

(The cascade's design simulates cascade fits, so it lives with them, in `ident.timedomain.cascade_design`.)
"""

from .static import (MIN_FORCE_RMS, NoiseModel, StaticDesign, compare_protocols, default_candidates,
                     min_detectable_ratio, optimal_directions, power, predict_dynamic, predict_static,
                     repetitions_needed)

__all__ = ["NoiseModel", "MIN_FORCE_RMS", "StaticDesign", "predict_static", "predict_dynamic", "power",
           "min_detectable_ratio", "repetitions_needed", "optimal_directions", "compare_protocols",
           "default_candidates"]

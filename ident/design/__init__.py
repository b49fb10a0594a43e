"""Experiment design: the predicted precision and power of a protocol for the static and dynamic fits, in
d = 1, 2 or 3 coordinates (a joint, the plane, space).

(The cascade's design simulates cascade fits, so it lives with them, in `ident.timedomain.cascade_design`.)
"""

from .static import (MIN_FORCE_RMS, NoiseModel, StaticDesign, check_stiffness, compare_protocols,
                     default_candidates, dynamic_power, htz_df, min_detectable_ratio, optimal_directions, power,
                     predict_dynamic, predict_static, repetitions_needed, wald_power)

__all__ = ["NoiseModel", "MIN_FORCE_RMS", "StaticDesign", "predict_static", "predict_dynamic", "power",
           "min_detectable_ratio", "repetitions_needed", "optimal_directions", "compare_protocols",
           "default_candidates", "wald_power", "htz_df", "dynamic_power", "check_stiffness"]

"""springlike.ident: the stiffness value object, estimators and inference.

Uses protocols, and synthetic's mechanics only.
"""

from .design import (NoiseModel, StaticDesign, compare_protocols, default_candidates, min_detectable_ratio,
                     optimal_directions, power, predict_dynamic, predict_static, repetitions_needed)
from .dynamic import DYNAMIC_VARIANTS, DynamicFit, filtered_kinematics, fit_dynamic
from .checks import check_excitation
from .hac import conditional_hac, default_lags, hac_auto, newey_west, newey_west_direct
from .inference import format_p, heteronymous_flag, satterthwaite_df, t_test
from .joint import JointStiffness, joint_stiffness, posture_from_metadata
from .robot import remove_handle_mass, subtract_calibration
from .robust import bm_df, cr2_cov
from .static import COV_TYPES, VARIANTS, EpochMeans, StaticFit, epoch_means, fit_static
from .stiffness import Ellipse, Stiffness, orientation_deg
from .summary import dynamic_summary, posture_text, static_summary
from .frf import FrfFit, fit_frf
from .irf import IrfFit, fit_irf
from .cascade import REFLEX_NONLINEARITIES, CascadeFit, fit_cascade
from .kalman import PROCESS_NOISE_GROUPS, fit_kalman, kalman_loglik
from .timevarying import TimeVaryingFit, fit_ensemble

__all__ = [
    "Stiffness", "Ellipse", "orientation_deg",
    "fit_static", "StaticFit", "epoch_means", "EpochMeans", "VARIANTS", "COV_TYPES", "cr2_cov", "bm_df",
    "check_excitation", "hac_auto", "conditional_hac",
    "heteronymous_flag", "satterthwaite_df", "t_test", "format_p",
    "static_summary", "dynamic_summary", "posture_text",
    "fit_dynamic", "DynamicFit", "DYNAMIC_VARIANTS", "filtered_kinematics", "newey_west", "newey_west_direct", "default_lags",
    "fit_frf", "FrfFit", "fit_irf", "IrfFit", "fit_cascade", "CascadeFit", "REFLEX_NONLINEARITIES", "remove_handle_mass", "subtract_calibration",
    "fit_kalman", "fit_ensemble", "TimeVaryingFit", "PROCESS_NOISE_GROUPS", "kalman_loglik",
    "joint_stiffness", "JointStiffness", "posture_from_metadata",
    "NoiseModel", "StaticDesign", "predict_static", "predict_dynamic", "power", "min_detectable_ratio",
    "repetitions_needed", "optimal_directions", "compare_protocols", "default_candidates",
]

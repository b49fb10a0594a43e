"""springlike.ident: the stiffness value object, estimators and inference.

Uses protocols, and synthetic's mechanics only. The estimator families are folders (`static`,
`timedomain`, `frequency`, `design`); each imports the shared core at this level (the n-D `Stiffness`,
checks, kinematics, inference: HAC, CR2, the exact reference) and nothing of a sibling family.
"""

from .design import (NoiseModel, StaticDesign, compare_protocols, default_candidates, min_detectable_ratio,
                     optimal_directions, power, predict_dynamic, predict_static, repetitions_needed)
from .timedomain import DYNAMIC_VARIANTS, DynamicFit, fit_dynamic
from .kinematics import filtered_kinematics
from .checks import check_excitation
from .hac import conditional_hac, default_lags, hac_auto, newey_west, newey_west_direct
from .inference import format_p, heteronymous_flag, satterthwaite_df, t_test
from .joint import JointStiffness, joint_stiffness, posture_from_metadata
from .robot import remove_handle_mass, subtract_calibration
from .robust import bm_df, cr2_cov
from .static import COV_TYPES, VARIANTS, EpochMeans, StaticFit, epoch_means, fit_static
from .stiffness import Ellipse, Stiffness, orientation_deg
from .text import posture_text
from .static import static_summary
from .timedomain import dynamic_summary
from .frequency import FrfFit, IrfFit, fit_frf, fit_irf
from .timedomain import REFLEX_NONLINEARITIES, CascadeFit, fit_cascade
from .timedomain import PROCESS_NOISE_GROUPS, fit_kalman, kalman_loglik
from .timedomain import TimeVaryingFit, fit_ensemble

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

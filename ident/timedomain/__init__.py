"""The time-domain family: the dynamic fit (K, B, M on whole series), the intrinsic/reflex cascade, the
time-varying Kalman and ensemble fits, and the cascade's design (which simulates cascade fits)."""

from .cascade import REFLEX_NONLINEARITIES, CascadeFit, fit_cascade
from .dynamic import DYNAMIC_VARIANTS, MIN_SAMPLES, DynamicFit, fit_dynamic
from .ensemble import TimeVaryingFit, fit_ensemble
from .kalman import PROCESS_NOISE_GROUPS, fit_kalman, kalman_loglik
from .summary import dynamic_summary

__all__ = ["fit_dynamic", "DynamicFit", "DYNAMIC_VARIANTS", "MIN_SAMPLES", "fit_cascade", "CascadeFit",
           "REFLEX_NONLINEARITIES", "fit_kalman", "kalman_loglik", "PROCESS_NOISE_GROUPS", "fit_ensemble",
           "TimeVaryingFit", "dynamic_summary"]

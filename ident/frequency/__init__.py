"""The frequency-domain family: the Welch and multisine-line frequency responses (frf), the two-sided
impulse response (irf), and K, B, M fitted to an impedance (kbm)."""

from .frf import FrfFit, fit_frf
from .irf import IrfFit, fit_irf

__all__ = ["fit_frf", "FrfFit", "fit_irf", "IrfFit"]

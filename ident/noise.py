"""The noise a design or a simulation assumes: force-sensor noise, encoder noise, trial-to-trial stiffness
variability."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from protocols.errors import DesignError

__all__ = ["NoiseModel", "MIN_FORCE_RMS"]

#: The quietest force noise a design takes, N: a micro-Newton is far below any force sensor's, and the predicted
#: standard errors, which scale with it, underflow a few decades further down.
MIN_FORCE_RMS = 1e-6

@dataclass(frozen=True)
class NoiseModel:
    """Force noise (RMS N, white when bandwidth is None, else a first-order low-pass corner in Hz),
    encoder noise (RMS m, white) and trial-to-trial stiffness variability (coefficient of variation)."""

    force_rms: float = 0.1
    force_bandwidth: float | None = None
    position_rms: float = 20e-6
    stiffness_cv: float = 0.0

    def __post_init__(self) -> None:
        for name in ("force_rms", "position_rms", "stiffness_cv"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise DesignError(f"invalid value for the noise '{name}' parameter: expected >= 0, but got {v!r}")
        if self.force_rms < MIN_FORCE_RMS:  # every predicted SE scales with it: below this they underflow
            raise DesignError(f"invalid value for the noise 'force_rms' parameter: expected at least "
                              f"{MIN_FORCE_RMS:g} N (no force sensor is quieter), but got {self.force_rms!r}")
        if self.force_bandwidth is not None and not self.force_bandwidth > 0:
            raise DesignError(f"invalid value for 'force_bandwidth': expected > 0 Hz or None, but got {self.force_bandwidth!r}")

    def rho(self, lag_s: NDArray) -> NDArray:
        """Autocorrelation of the force noise at lags (s)."""
        if self.force_bandwidth is None:
            return (np.asarray(lag_s) == 0).astype(float)
        return np.exp(-2.0 * np.pi * self.force_bandwidth * np.abs(lag_s))

"""The robot's own dynamics removed from a fit: the handle's mass beyond the force sensor, and an
empty-handle calibration recording.

The sensor reads the force through the handle, so a handle of mass m between the sensor and the hand
adds m to every apparent mass: F_sensor = F_hand - m a. The hand's own M is the fitted one minus m I, and,
with Z = K + jwB - w^2 M, its impedance is Z_hand = Z + w^2 m I. K and B are
untouched (the static fit sees no acceleration, so it is unchanged), and so are the standard errors: m is
a known constant.

Each fit class does its own arithmetic (``minus_calibration(empty)``, ``without_handle_mass(m)``); these
functions check the request and dispatch, so the core imports no estimator family.
"""

from __future__ import annotations

import numpy as np

from protocols.errors import DesignError

from .inference import satterthwaite_sum_df

__all__ = ["remove_handle_mass", "subtract_calibration", "satterthwaite_sum_df"]


def subtract_calibration(fit, empty):
    """The subject's fit: `fit` minus `empty`, the same method's fit of an empty-handle recording made
    with the same protocol (the robot's own stiffness, viscosity, mass and sensor offset).

    The two recordings are independent, so the covariances add; each test's df is the
    Welch-Satterthwaite df of the sum of the two variances. For the dynamic fit (one t df for all
    entries) the curl's variances weight it; for the frequency response, the median of the bins'.
    """
    if type(fit) is not type(empty):
        raise DesignError(f"the calibration was fitted as {type(empty).__name__}, the subject as {type(fit).__name__}; "
                          "fit both with the same method")
    if not hasattr(fit, "minus_calibration"):
        raise DesignError(f"a calibration cannot be subtracted from a {getattr(fit, 'method', type(fit).__name__)} fit")
    return fit.minus_calibration(empty)


def remove_handle_mass(fit, mass: float):
    """`fit` with a handle of `mass` kg (between the force sensor and the hand) removed from its M.

    For the impulse response only M (from the IRF's second moment) is corrected: the handle adds
    m delta''(tau) to h, which a band-limited IRF of finite rank represents only approximately, so h
    itself is left as estimated (hand plus handle).
    """
    import dataclasses

    if not (np.isfinite(mass) and 0 <= mass <= 100):
        raise DesignError(f"invalid value for the 'handle_mass' parameter: expected 0 to 100 kg, but got {mass!r}")
    if hasattr(fit, "without_handle_mass"):
        return fit.without_handle_mass(float(mass))
    if getattr(fit, "method", None) in ("static", "timevarying"):  # no acceleration term: nothing to remove
        return dataclasses.replace(fit, metadata={**fit.metadata, "handle_mass_kg": float(mass)})
    raise DesignError(f"the handle's mass cannot be removed from a {getattr(fit, 'method', type(fit).__name__)} fit")

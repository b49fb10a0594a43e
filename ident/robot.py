"""The robot's own dynamics removed from a fit: the handle's mass beyond the force sensor.

The sensor reads the force through the handle, so a handle of mass m between the sensor and the hand
adds m to every apparent mass: F_sensor = F_hand - m a. The hand's own M is the fitted one minus m I, and,
with Z = K + jwB - w^2 M, its impedance is Z_hand = Z + w^2 m I. K and B are
untouched (the static fit sees no acceleration, so it is unchanged), and so are the standard errors: m is
a known constant.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from protocols.errors import DesignError

__all__ = ["remove_handle_mass"]


def remove_handle_mass(fit, mass: float):
    """`fit` with a handle of `mass` kg (between the force sensor and the hand) removed from its M."""
    from .dynamic import DynamicFit
    from .frf import FrfFit

    if not (np.isfinite(mass) and 0 <= mass <= 100):
        raise DesignError(f"invalid value for the 'handle_mass' parameter: expected 0 to 100 kg, but got {mass!r}")
    meta = {**fit.metadata, "handle_mass_kg": float(mass)}
    if isinstance(fit, DynamicFit):
        params = fit.params.copy()
        params[5:7] += mass * np.eye(2)  # rows 5, 6: coefficients of ax, ay, which are -M^T
        return dataclasses.replace(fit, params=params, metadata=meta)
    if isinstance(fit, FrfFit):
        w2 = (2 * np.pi * fit.frequencies_hz) ** 2
        return dataclasses.replace(fit, M=fit.M - mass * np.eye(2), metadata=meta,
                                   impedance=fit.impedance + w2[:, None, None] * mass * np.eye(2))
    return dataclasses.replace(fit, metadata=meta) if dataclasses.is_dataclass(fit) else fit

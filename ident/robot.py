"""The robot's own dynamics removed from a fit: the handle's mass beyond the force sensor, and an
empty-handle calibration recording.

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

__all__ = ["remove_handle_mass", "subtract_calibration", "satterthwaite_sum_df"]


def satterthwaite_sum_df(v1, df1, v2, df2):
    """Welch-Satterthwaite df of a difference of two independent estimates with variances v1, v2."""
    v1, df1, v2, df2 = (np.asarray(x, dtype=float) for x in (v1, df1, v2, df2))
    den = v1**2 / df1 + v2**2 / df2
    return np.where(den > 0, (v1 + v2) ** 2 / np.where(den > 0, den, 1.0), np.minimum(df1, df2))


def _kbm_minus(fit, empty) -> dict:
    """K, B, M of a `KbmFitMixin` fit minus the calibration's, and their SEs (and the curl's) in quadrature."""
    out = {"curl_se": float(np.hypot(fit.curl_se, empty.curl_se))}
    for name in ("K", "B", "M"):
        out[name] = getattr(fit, name) - getattr(empty, name)
        out[f"{name}_se"] = np.hypot(getattr(fit, f"{name}_se"), getattr(empty, f"{name}_se"))
    return out


def subtract_calibration(fit, empty):
    """The subject's fit: `fit` minus `empty`, the same method's fit of an empty-handle recording made
    with the same protocol (the robot's own stiffness, viscosity, mass and sensor offset).

    The two recordings are independent, so the covariances add; each test's df is the
    Welch-Satterthwaite df of the sum of the two variances. For the dynamic fit (one t df for all
    entries) the curl's variances weight it; for the frequency response, the median of the bins'.
    """
    from .dynamic import DynamicFit
    from .frf import FrfFit
    from .irf import IrfFit
    from .static import StaticFit

    if type(fit) is not type(empty):
        raise DesignError(f"the calibration was fitted as {type(empty).__name__}, the subject as {type(fit).__name__}; "
                          "fit both with the same method")
    meta = {**fit.metadata, "calibration": empty.source}
    if isinstance(fit, StaticFit):
        k_df = None
        if fit.K_df is not None and empty.K_df is not None:
            k_df = satterthwaite_sum_df(fit.K_se**2, fit.K_df, empty.K_se**2, empty.K_df)
        return dataclasses.replace(
            fit, params=fit.params - empty.params, cov=fit.cov + empty.cov, metadata=meta, K_df=k_df,
            reference=None,  # each fit's exact reference is of its own statistic, not of the difference's: t
            curl_se=float(np.hypot(fit.curl_se, empty.curl_se)),
            curl_df=float(satterthwaite_sum_df(fit.curl_se**2, fit.curl_df, empty.curl_se**2, empty.curl_df)))
    if isinstance(fit, DynamicFit):
        df = float(satterthwaite_sum_df(fit.curl_se**2, fit.df, empty.curl_se**2, empty.df))
        return dataclasses.replace(fit, params=fit.params - empty.params, cov=fit.cov + empty.cov, df=df,
                                   metadata=meta)
    if isinstance(fit, FrfFit):
        if fit.frequencies_hz.shape != empty.frequencies_hz.shape or not np.allclose(fit.frequencies_hz,
                                                                                      empty.frequencies_hz):
            raise DesignError("the calibration's frequencies differ from the subject's; use the same --segment "
                              "and sampling rate")
        dof = float(satterthwaite_sum_df(np.median(fit.impedance_var), fit.dof, np.median(empty.impedance_var),
                                         empty.dof))
        pdf = float(satterthwaite_sum_df(fit.curl_se**2, fit.param_df, empty.curl_se**2, empty.param_df))
        bdf = float(satterthwaite_sum_df(np.median(fit.B_se**2), fit.B_df, np.median(empty.B_se**2), empty.B_df))
        return dataclasses.replace(
            fit, impedance=fit.impedance - empty.impedance, impedance_var=fit.impedance_var + empty.impedance_var,
            dof=dof, param_df=pdf, B_df=bdf, metadata=meta, **_kbm_minus(fit, empty))
    if isinstance(fit, IrfFit):
        if fit.lags_s.shape != empty.lags_s.shape or not np.allclose(fit.lags_s, empty.lags_s):
            raise DesignError("the calibration's lags differ from the subject's; use the same --max-lag and "
                              "sampling rate")
        df = float(satterthwaite_sum_df(fit.curl_se**2, fit.df, empty.curl_se**2, empty.df))
        return dataclasses.replace(fit, h=fit.h - empty.h, h_se=np.hypot(fit.h_se, empty.h_se), df=df,
                                   metadata=meta, **_kbm_minus(fit, empty))
    raise DesignError(f"a calibration cannot be subtracted from a {getattr(fit, 'method', type(fit).__name__)} fit")


def remove_handle_mass(fit, mass: float):
    """`fit` with a handle of `mass` kg (between the force sensor and the hand) removed from its M.

    For the impulse response only M (from the IRF's second moment) is corrected: the handle adds
    m delta''(tau) to h, which a band-limited IRF of finite rank represents only approximately, so h
    itself is left as estimated (hand plus handle).
    """
    from .dynamic import DynamicFit
    from .frf import FrfFit
    from .irf import IrfFit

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
    if isinstance(fit, IrfFit):  # M from the second moment; h keeps the handle's m delta'' (see the docstring)
        return dataclasses.replace(fit, M=fit.M - mass * np.eye(2), metadata=meta)
    if getattr(fit, "method", None) in ("static", "timevarying"):  # no acceleration term: nothing to remove
        return dataclasses.replace(fit, metadata=meta)
    raise DesignError(f"the handle's mass cannot be removed from a {getattr(fit, 'method', type(fit).__name__)} fit")

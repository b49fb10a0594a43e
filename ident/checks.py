"""Checks every estimator makes before fitting: the data must carry a response to fit.

A force that is constant, or whose variation does not exceed its own noise
floor, and a position that never moves beyond its encoder noise, identify
nothing: a least-squares fit would still return numbers (K = 0 from a zero
force). The noise floor of a channel is its white-noise level estimated from
first differences, 1.4826 MAD(diff x) / sqrt(2), which slow (perturbation-band)
content barely touches at logging rates; a channel "varies" when its standard
deviation exceeds `MIN_EXCESS` times that floor. A force as rough as its own first differences still
carries a response when the position's motion explains most of it (`MIN_MOTION_SHARE`): the inertial
force of an acceleration flat to the Nyquist frequency is such a force.

The position must also move in every one of its d dimensions: along the minor
axis of its covariance ellipse (ellipsoid in 3-D) its SD must exceed
`MIN_PLANAR_EXCESS` times the noise floor along that axis and
`MIN_PLANAR_RATIO` times the SD along the major axis. Motion along one line
identifies only one column of K; the other column's estimate is noise
(Kyy = -758 +/- 607 against a truth of 246 from motion along x).
"""

from __future__ import annotations

import numpy as np

from protocols.errors import DesignError
from protocols.recording import Recording

__all__ = ["check_excitation", "centred", "column_median", "warn_if_force_sign_inverted", "MIN_EXCESS", "MIN_MOTION_SHARE", "MIN_PLANAR_EXCESS", "MIN_PLANAR_RATIO",
           "SIGN_SE"]

#: A channel varies when its SD exceeds this multiple of its first-difference noise floor.
MIN_EXCESS = 1.05
#: The position's minor-axis SD must exceed this multiple of the noise floor along that axis...
MIN_PLANAR_EXCESS = MIN_EXCESS
#: ... and this fraction of its major-axis SD.
MIN_PLANAR_RATIO = 1e-3
#: A mass (inertia) this many standard errors below zero on every axis is a force of the wrong sign.
SIGN_SE = 5.0


#: A longer channel's noise floor is taken from this many evenly spaced blocks of `FLOOR_BLOCK` consecutive
#: samples (the median of 120,000 first differences is within about 0.5 % of the whole record's; on 10 min at
#: 1 kHz the whole-record medians were 80 of the dynamic fit's 295 ms).
FLOOR_BLOCKS, FLOOR_BLOCK = 12, 10_000


def column_median(a: np.ndarray) -> np.ndarray:
    """The median down each column of a finite (n, k) array, equal to np.median(a, axis=0).

    By one partition of the contiguous transpose: np.median down the rows of a narrow array took 8.5 ms on
    120,000 x 4 (a 40-epoch recording's first differences), this 2.6 ms."""
    rows = np.ascontiguousarray(a.T)
    n = rows.shape[1]
    half = n // 2
    if n % 2:
        return np.partition(rows, half, axis=1)[:, half]
    part = np.partition(rows, [half - 1, half], axis=1)
    return 0.5 * (part[:, half - 1] + part[:, half])


def _floor(z: np.ndarray) -> np.ndarray:
    n = z.shape[0]
    if n > 2 * FLOOR_BLOCKS * FLOOR_BLOCK:
        starts = np.linspace(0, n - FLOOR_BLOCK, FLOOR_BLOCKS).astype(int)
        diffs = np.concatenate([np.diff(z[s : s + FLOOR_BLOCK], axis=0) for s in starts])
    else:
        diffs = np.diff(z, axis=0)
    return 1.4826 * column_median(np.abs(diffs)) / np.sqrt(2.0)


#: ... unless the position's motion explains at least this share of the force's variance: a force as rough as its
#: first differences can still be the response, an inertial one to an acceleration flat to the Nyquist frequency
MIN_MOTION_SHARE = 0.5


def _motion_share(recording: Recording) -> float:
    """The share of the force's variance that least squares on the position and its first and second differences
    explains (pooled over the force's rows; about 3 d / n for a force of noise alone); the commanded position's,
    when there is one (free of encoder noise, whose differences hide the rough part of the motion)."""
    pos = recording.position if recording.commanded is None else recording.commanded
    x = pos - pos.mean(axis=0)
    f = (recording.force - recording.force.mean(axis=0))[1:-1]
    design = np.column_stack([x[1:-1], x[2:] - x[:-2], x[2:] - 2.0 * x[1:-1] + x[:-2]])
    total = float(np.sum(f * f))
    if total == 0.0:
        return 0.0
    resid = f - design @ np.linalg.lstsq(design, f, rcond=None)[0]
    return 1.0 - float(np.sum(resid * resid)) / total


def centred(z: np.ndarray) -> np.ndarray:
    """z minus its column means, the means by a matrix product: numpy's reductions down the rows of a narrow
    array cost 9 ms more on 600,000 x 2."""
    return z - np.ones(z.shape[0]) @ z / z.shape[0]


def _covariance(z: np.ndarray) -> np.ndarray:
    """The columns' covariance (divisor n) by matrix products: numpy's reductions down the rows of a narrow
    array cost 24 ms for `std` on 600,000 x 2, these 8."""
    c = centred(z)
    return c.T @ c / z.shape[0]


def check_excitation(recording: Recording) -> None:
    """Raise DesignError (one line, naming the file) if the force or the position carries no response."""
    src = recording.source
    joint = recording.coordinates == "joint"
    for name, z, unit in (("force", recording.force, "N m" if joint else "N"),
                          ("position", recording.position, "rad" if joint else "m")):
        cov = _covariance(z)
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        if not np.any(sd > 0):
            what = "is constant" if name == "force" else "never moves"
            raise DesignError(f"{src}: the {name} {what} over the whole recording ({', '.join(f'{v:.6g}' for v in z[0])} "
                              f"{unit}); there is no response to fit")
        floor = _floor(z)
        if np.all(sd <= MIN_EXCESS * floor) and not (name == "force" and _motion_share(recording) >= MIN_MOTION_SHARE):
            verb = "varies" if name == "force" else "moves"
            raise DesignError(f"{src}: the {name} never {verb} beyond its own noise (SD {float(sd.max()):.3g} {unit} "
                              f"against a noise floor of {float(floor.max()):.3g} {unit}); there is no response to fit")
    dof = recording.dof
    if dof == 1:
        return
    evals, evecs = np.linalg.eigh(cov)  # the position's, the loop's last channel
    sds = np.sqrt(np.maximum(evals, 0.0))
    minor, major = sds[0], sds[-1]
    floor = float(_floor((recording.position @ evecs[:, 0])[:, None])[0])
    if minor <= MIN_PLANAR_EXCESS * floor or minor <= MIN_PLANAR_RATIO * major:
        across = f"{1e3 * minor:.3g} mm across it against a noise floor of {1e3 * floor:.3g} mm"
        if dof == 2 or sds[1] <= MIN_PLANAR_EXCESS * floor or sds[1] <= MIN_PLANAR_RATIO * major:
            axis = evecs[:, -1]
            where = (f"direction {int(round(float(np.degrees(np.arctan2(axis[1], axis[0]))))) % 180} deg" if dof == 2
                     else "direction (" + ", ".join(f"{v:.2f}" for v in axis * np.sign(axis[np.abs(axis).argmax()])) + ")")
            raise DesignError(f"{src}: the position moves along one line only ({where}; SD {1e3 * major:.3g} mm along "
                              f"it, {across}); K cannot be identified in {dof}-D: perturb in at least "
                              f"{'two non-collinear' if dof == 2 else 'three non-coplanar'} directions")
        normal = evecs[:, 0] * np.sign(evecs[np.abs(evecs[:, 0]).argmax(), 0])
        raise DesignError(f"{src}: the position moves in one plane only (normal (" + ", ".join(f"{v:.2f}" for v in normal)
                          + f"); {across}); K cannot be identified in 3-D: perturb in at least 3 non-coplanar "
                          "directions, or read the file with --dof 2")


def warn_if_force_sign_inverted(M, M_se, K, metadata: dict, source: str) -> None:
    """Warn (DataWarning) when the fitted mass or inertia is negative on every axis by more than `SIGN_SE`
    standard errors and the stiffness's diagonal is negative too: a limb (and a handle) has positive mass, so
    the force read is the force *on* the limb, not the limb's force on the handle (springlike's sign), and
    the other sign of --force-sign is the one to use. (REKLAB's ankle records read with --force-sign -1 give
    K, B and I of -77 N m/rad, -1.4 N m s/rad and -0.013 kg m^2, 41 standard errors below zero.)"""
    import warnings

    from protocols.errors import DataWarning

    m, se, k = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (M, M_se, K))
    dm, dse, dk = np.diag(m), np.diag(se), np.diag(k)
    if not (np.all(dm < -SIGN_SE * np.maximum(dse, 1e-300)) and np.all(dk < 0)):
        return
    joint = metadata.get("coordinates") == "joint"
    given = float(metadata.get("force_sign", 1.0))
    what = "inertia" if joint else "mass"
    unit = "kg m^2" if joint else "kg"
    z = float(np.min(-dm / np.maximum(dse, 1e-300)))
    warnings.warn(f"{source}: the fitted {what} is negative ({', '.join(f'{v:.3g}' for v in dm)} {unit}, at least "
                  f"{z:.0f} standard errors below zero), and so is the stiffness: the force read is the force on the "
                  f"{'joint' if joint else 'limb'}, not its force on the handle; read the file with --force-sign "
                  f"{-given:g}", DataWarning, stacklevel=3)

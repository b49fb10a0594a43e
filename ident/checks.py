"""Checks every estimator makes before fitting: the data must carry a response to fit.

A force that is constant, or whose variation does not exceed its own noise
floor, and a position that never moves beyond its encoder noise, identify
nothing: a least-squares fit would still return numbers (K = 0 from a zero
force). The noise floor of a channel is its white-noise level estimated from
first differences, 1.4826 MAD(diff x) / sqrt(2), which slow (perturbation-band)
content barely touches at logging rates; a channel "varies" when its standard
deviation exceeds `MIN_EXCESS` times that floor.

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

__all__ = ["check_excitation", "MIN_EXCESS", "MIN_PLANAR_EXCESS", "MIN_PLANAR_RATIO"]

#: A channel varies when its SD exceeds this multiple of its first-difference noise floor.
MIN_EXCESS = 1.05
#: The position's minor-axis SD must exceed this multiple of the noise floor along that axis...
MIN_PLANAR_EXCESS = MIN_EXCESS
#: ... and this fraction of its major-axis SD.
MIN_PLANAR_RATIO = 1e-3


def _floor(z: np.ndarray) -> np.ndarray:
    return 1.4826 * np.median(np.abs(np.diff(z, axis=0)), axis=0) / np.sqrt(2.0)


def check_excitation(recording: Recording) -> None:
    """Raise DesignError (one line, naming the file) if the force or the position carries no response."""
    src = recording.source
    joint = recording.coordinates == "joint"
    for name, z, unit in (("force", recording.force, "N m" if joint else "N"),
                          ("position", recording.position, "rad" if joint else "m")):
        sd = z.std(axis=0)
        if not np.any(sd > 0):
            what = "is constant" if name == "force" else "never moves"
            raise DesignError(f"{src}: the {name} {what} over the whole recording ({', '.join(f'{v:.6g}' for v in z[0])} "
                              f"{unit}); there is no response to fit")
        floor = _floor(z)
        if np.all(sd <= MIN_EXCESS * floor):
            verb = "varies" if name == "force" else "moves"
            raise DesignError(f"{src}: the {name} never {verb} beyond its own noise (SD {float(sd.max()):.3g} {unit} "
                              f"against a noise floor of {float(floor.max()):.3g} {unit}); there is no response to fit")
    dof = recording.dof
    if dof == 1:
        return
    d = recording.position - recording.position.mean(axis=0)
    evals, evecs = np.linalg.eigh(d.T @ d / d.shape[0])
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

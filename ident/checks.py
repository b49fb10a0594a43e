"""Checks every estimator makes before fitting: the data must carry a response to fit.

A force that is constant, or whose variation does not exceed its own noise
floor, and a position that never moves beyond its encoder noise, identify
nothing: a least-squares fit would still return numbers (K = 0 from a zero
force). The noise floor of a channel is its white-noise level estimated from
first differences, 1.4826 MAD(diff x) / sqrt(2), which slow (perturbation-band)
content barely touches at logging rates; a channel "varies" when its standard
deviation exceeds `MIN_EXCESS` times that floor.
"""

from __future__ import annotations

import numpy as np

from protocols.errors import DesignError
from protocols.recording import Recording

__all__ = ["check_excitation", "MIN_EXCESS"]

#: A channel varies when its SD exceeds this multiple of its first-difference noise floor.
MIN_EXCESS = 1.05


def _floor(z: np.ndarray) -> np.ndarray:
    return 1.4826 * np.median(np.abs(np.diff(z, axis=0)), axis=0) / np.sqrt(2.0)


def check_excitation(recording: Recording) -> None:
    """Raise DesignError (one line, naming the file) if the force or the position carries no response."""
    src = recording.source
    for name, z, unit in (("force", recording.force, "N"), ("position", recording.position, "m")):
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

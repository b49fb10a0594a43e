"""Data-quality warnings that every file reader shares: isolated spikes and gaps in the time base.

A flipped digit in a CSV, a damaged message or a sensor glitch makes one
sample jump far outside the signal's noise; a dropped chunk or lost messages
leave a gap. Neither can be refused on format grounds (the file is valid),
and either can move K by many standard errors, so both are named in a
DataWarning before any fit uses the data.

- **Spike**: the second difference s_i = x_i - (x_{i-1} + x_{i+1}) / 2 of a
  channel exceeds `SPIKE_NOISE_RATIO` times its robust noise scale (1.4826
  MAD of s) *and* `SPIKE_RANGE_FRACTION` of the channel's robust range (its
  0.5-99.5 percentile span), so that smooth noise-free signals and small
  harmless deviations are not flagged.
- **Gap**: a time step longer than `GAP_RATIO` times the median step.
"""

from __future__ import annotations

import warnings

import numpy as np

from .errors import DataWarning

__all__ = ["warn_on_damage", "SPIKE_NOISE_RATIO", "SPIKE_RANGE_FRACTION", "GAP_RATIO"]

SPIKE_NOISE_RATIO = 50.0
SPIKE_RANGE_FRACTION = 0.05
GAP_RATIO = 5.0


def _spikes(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices and sizes of the isolated spikes of one channel (see the module docstring)."""
    if x.size < 5:
        return np.zeros(0, np.int64), np.zeros(0)
    s = x[1:-1] - 0.5 * (x[:-2] + x[2:])
    scale = 1.4826 * np.median(np.abs(s - np.median(s)))
    lo, hi = np.percentile(x, [0.5, 99.5])
    limit = max(SPIKE_NOISE_RATIO * scale, SPIKE_RANGE_FRACTION * (hi - lo))
    if not limit > 0:
        return np.zeros(0, np.int64), np.zeros(0)
    a = np.abs(s)
    peak = np.ones(a.size, bool)  # a spike's neighbours have half its second difference: count the spike once
    peak[1:] &= a[1:] >= a[:-1]
    peak[:-1] &= a[:-1] >= a[1:]
    hit = np.flatnonzero((a > limit) & peak)
    return hit + 1, s[hit]


def warn_on_damage(recording, source: str) -> None:
    """DataWarnings for the isolated spikes of position and force, and for gaps in the time base."""
    t = recording.t
    for name, data, unit in (("position", recording.position, "m"), ("force", recording.force, "N")):
        for k, axis in enumerate("xy"):
            idx, size = _spikes(data[:, k])
            if idx.size:
                j = int(np.argmax(np.abs(size)))
                warnings.warn(f"{source}: {name} {axis} has {idx.size} isolated spike(s), the largest "
                              f"{float(size[j]):.3g} {unit} at t = {float(t[idx[j]]):.3f} s, far outside its "
                              "noise (a damaged file or a sensor glitch?); they are fitted as they are",
                              DataWarning, stacklevel=3)
    if t.size > 2:
        dt = np.diff(t)
        step = float(np.median(dt))
        gaps = np.flatnonzero(dt > GAP_RATIO * step)
        if gaps.size:
            j = int(gaps[np.argmax(dt[gaps])])
            warnings.warn(f"{source}: the time base has {gaps.size} gap(s) longer than {GAP_RATIO:g} samples, the "
                          f"longest {float(dt[j]):.3g} s after t = {float(t[j]):.3f} s (dropped messages or a "
                          "damaged file?)", DataWarning, stacklevel=3)

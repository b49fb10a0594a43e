"""Data-quality warnings that every file reader shares: isolated spikes and gaps in the time base.

A flipped digit in a CSV, a damaged message or a sensor glitch makes one
sample jump far outside the signal's noise; a dropped chunk or lost messages
leave a gap. Neither can be refused on format grounds (the file is valid),
and either can move K by many standard errors, so both are named in a
DataWarning before any fit uses the data.

- **Spike**: a short excursion, 1 to `MAX_SPIKE_RUN` (8) samples that jump
  away from the signal and back: a first difference h with 2|h| (the second
  difference a lone spike makes) larger than `SPIKE_NOISE_RATIO` times the
  channel's robust second-difference scale (1.4826 MAD: the noise, not the
  signal's own motion, which a first-difference scale would count) *and*
  |h| larger than `SPIKE_RANGE_FRACTION` of its robust range (its 0.5-99.5
  percentile span), then a first difference back of -h within a
  quarter of |h|, with every difference inside the excursion and the one on
  either side under a quarter of |h| (a lone flipped value is the run of one;
  a zeroed run of a damaged file is flat inside). A fast but genuine transient
  is smooth over its samples and is not one: the torque bumps of a
  pseudo-random binary perturbation's switches (5 ms, 10 N m through the
  inertia in REKLAB's real ankle records, 146-256 per record) were flagged by
  a second-difference rule that took any large curvature for a spike.
- **Gap**: a time step longer than `GAP_RATIO` times the median step.
"""

from __future__ import annotations

import warnings

import numpy as np

from .errors import DataWarning

__all__ = ["warn_on_damage", "SPIKE_NOISE_RATIO", "SPIKE_RANGE_FRACTION", "MAX_SPIKE_RUN", "GAP_RATIO"]

SPIKE_NOISE_RATIO = 50.0
MAX_SPIKE_RUN = 8
SPIKE_RANGE_FRACTION = 0.05
GAP_RATIO = 5.0


def _spikes(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (first sample) and sizes of the short excursions of one channel (see the module docstring)."""
    if x.size < 5:
        return np.zeros(0, np.int64), np.zeros(0)
    dx = np.diff(x)
    d2 = np.diff(dx)
    scale = 1.4826 * np.median(np.abs(d2 - np.median(d2)))
    lo, hi = np.percentile(x, [0.5, 99.5])
    limit = max(0.5 * SPIKE_NOISE_RATIO * scale, SPIKE_RANGE_FRACTION * (hi - lo))
    if not limit > 0:
        return np.zeros(0, np.int64), np.zeros(0)
    a = np.abs(dx)
    starts, sizes = [], []
    for i in np.flatnonzero(a > limit):
        h = dx[i]
        quiet = 0.25 * abs(h)
        if i > 0 and a[i - 1] >= quiet:
            continue
        for j in range(i + 1, min(i + 1 + MAX_SPIKE_RUN, dx.size)):
            if a[j] < quiet:
                continue  # inside the excursion: flat
            if np.sign(dx[j]) == -np.sign(h) and abs(h + dx[j]) < quiet and (j + 1 >= dx.size or a[j + 1] < quiet):
                starts.append(i + 1)
                sizes.append(h)
            break
    return np.asarray(starts, dtype=np.int64), np.asarray(sizes)


def warn_on_damage(recording, source: str) -> None:
    """DataWarnings for the isolated spikes of position and force, and for gaps in the time base."""
    t = recording.t
    joint = recording.coordinates == "joint"
    for name, data, unit in (("position", recording.position, "rad" if joint else "m"),
                             ("force", recording.force, "N m" if joint else "N")):
        for k, axis in enumerate("xyz"[: data.shape[1]]):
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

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
  harmless deviations are not flagged, *and* it has a lone sample's
  signature: a jump of h in one sample on a smooth signal makes s_i = h and
  s_(i-1) = s_(i+1) = -h/2, so both neighbours' second differences must be of
  the opposite sign and at least a quarter of |s_i|, and the sample lies
  beyond both neighbours (above both or below both), not between them, in
  quiet surroundings (no second difference within 5 samples beyond the two
  neighbours' reaches a quarter of |s_i|). A fast but genuine
  transient is smooth over its few samples and has not that signature: the
  torque peaks of a pseudo-random binary perturbation's switches (a 5 ms,
  10 N m bump through the inertia in REKLAB's ankle records) have neighbours
  whose second differences share the peak's sign, and were flagged by the
  second difference alone (160-250 "spikes" per real record).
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
    before = np.concatenate([[0.0], s[:-1]])
    after = np.concatenate([s[1:], [0.0]])
    lone = (before * s < 0) & (after * s < 0) & (np.minimum(np.abs(before), np.abs(after)) >= 0.25 * np.abs(s))
    lone &= (x[1:-1] - x[:-2]) * (x[1:-1] - x[2:]) > 0  # beyond both neighbours, not between them
    cand = np.flatnonzero(lone & (np.abs(s) > limit))
    if cand.size:  # in quiet surroundings: no other large second difference within 5 samples
        a = np.abs(s)
        windows = np.stack([a[np.clip(cand + k, 0, a.size - 1)] for k in (-5, -4, -3, -2, 2, 3, 4, 5)])
        quiet = windows.max(axis=0) < 0.25 * a[cand]
        lone[:] = False
        lone[cand[quiet]] = True
    hit = np.flatnonzero((np.abs(s) > limit) & lone)
    return hit + 1, s[hit]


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

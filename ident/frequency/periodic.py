"""A multisine recognised from the data, for a file that has lost its protocol's metadata.

The project's multisine puts each axis on its own lines (x the odd harmonics of 1/T, y the even), and is
read at them (`ident.frequency.lines`): over 60 records (3 periods of 10 s, 0.2 N) the z RMS of K, B and M
there is 0.96-1.23; read by Welch, 1.03-1.36 (B's off-diagonal the worst), SEs up to a quarter small. The
lines need the period, a window of whole periods at full strength and each axis's lines; the protocol's
metadata name them, and a CSV or a lab's file usually does not carry it. This module finds them in the
displacement (the command's, when logged: it carries no encoder or servo noise). A periodic input with
every axis on the same lines cannot be read column by column at its lines; Welch's SEs hold on it (z RMS
0.89-1.15 on 60 records of 3 periods of 20 s, the tests' independent generator), and it stays Welch's.

1. **The period.** The normalised autocorrelation r(L) = sum x_t . x_(t+L) / sqrt(sum x_t^2 sum x_(t+L)^2),
   over the overlap, on every sample 5 ms apart (one FFT), at lags of `MIN_PERIOD_S` to half the record:
   if its largest is at least `COARSE_CORRELATION`, the first lag that correlates within 0.1 of it, at its
   local maximum (the fundamental: a period's multiples correlate as well), refined to the sample at the
   full rate. A Gaussian perturbation of 10 Hz band over 30 s has about 600 independent samples (its
   largest r is about 0.15); a multisine's is below 1 only by its ramps and rests.
2. **That it repeats, and where.** The relative mismatch of the record and itself one period later,
   |x_(t+N) - x_t|^2 / (|x_t|^2 + |x_(t+N)|^2), averaged over a tenth of a period, is under `MAX_MISMATCH`
   (where the input is there at all: a logged command is exactly zero before the perturbation) over a run of
   at least one period: that run, plus the period, holds 2 or more whole periods, and the window is centred
   in it (the file's 'hold' phase where it labels one). The run reaches a little into the tapers, where
   the amplitude is within a few per cent of full (26 samples of a 250-sample taper in the tests). From a
   logged command, which has no noise, the window is the one of whole periods in the run whose own pairs
   (x_t, x_(t+N)) mismatch the least: exact (centred, it began 30-64 ms into a fade on 5 of 60 records of an
   independent review's generator, and the command's lines leaked).
3. **The lines.** The DFT of the window puts a periodic signal on every P-th bin (P periods). A bin is
   excited on an axis when its power exceeds `LINE_SNR` times the median of that axis's non-harmonic bins,
   and it belongs to the axis whose power there is at least `DOMINANCE` times every other's. The lines
   estimator needs each axis on its own lines (the project's multisine: x the odd harmonics, y the even); an
   input that excites several axes on one line, or gives an axis fewer than 2 lines, is periodic but not
   such a multisine (`None`, with the reason).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocols.errors import RecordingError
from protocols.recording import AXES, Recording

from ..checks import centred
from .lines import _full_strength

__all__ = ["detect_multisine", "periodic_input", "MIN_PERIOD_S", "MAX_MISMATCH"]

#: Shortest period looked for, s.
MIN_PERIOD_S = 1.0
#: r at the coarse search's best lag that makes it a candidate period.
COARSE_CORRELATION = 0.5
#: Relative mismatch of the record and itself one period later inside the full-strength window.
MAX_MISMATCH = 0.02
#: ... where the power over that tenth is at least this share of its largest (a command's exact zeros excluded).
MIN_LEVEL = 1e-6
#: An excited line's power over the median power of its axis's non-harmonic bins.
LINE_SNR = 100.0
#: A line's axis: its power there at least this multiple of every other axis's.
DOMINANCE = 10.0
#: The coarse search's sampling interval, s.
_BLOCK_S = 0.005


def _lag_correlations(x: NDArray, lags: NDArray) -> NDArray:
    """r(L) for each lag, by dot products over the overlap (full rate)."""
    n = x.shape[0]
    energy = np.concatenate([[0.0], np.cumsum(np.einsum("ij,ij->i", x, x))])
    out = np.empty(lags.size)
    for k, lag in enumerate(lags):
        num = float(np.einsum("ij,ij->", x[: n - lag], x[lag:]))
        den = np.sqrt((energy[n - lag] - energy[0]) * (energy[n] - energy[lag]))
        out[k] = num / den if den > 0 else 0.0
    return out


def _period(x: NDArray, rate: float) -> tuple[int, float] | None:
    """(samples per period, r there) of a periodic x (n, d), or None."""
    n = x.shape[0]
    q = max(1, int(round(_BLOCK_S * rate)))
    nc = n // q
    lo = int(np.ceil(MIN_PERIOD_S * rate / q))
    if nc // 2 <= lo + 1:
        return None
    xc = centred(x[: nc * q : q])  # every q-th sample: the encoder noise it aliases does not move r
    nfft = 1 << int(np.ceil(np.log2(2 * nc)))
    spec = np.fft.rfft(xc, nfft, axis=0)
    auto = np.fft.irfft(np.sum(spec.real**2 + spec.imag**2, axis=1), nfft)[:nc]
    energy = np.concatenate([[0.0], np.cumsum(np.einsum("ij,ij->i", xc, xc))])
    lags = np.arange(lo, nc // 2 + 1)
    den = np.sqrt(energy[nc - lags] * (energy[nc] - energy[lags]))
    r = np.where(den > 0, auto[lags] / np.where(den > 0, den, 1.0), 0.0)
    best = int(np.argmax(r))
    if r[best] < COARSE_CORRELATION:
        return None
    # the fundamental: a period's multiples correlate as well (a little less, over less overlap), so the first
    # lag that correlates nearly as well as the best, at its local maximum
    near = np.flatnonzero(r >= max(COARSE_CORRELATION, r[best] - 0.1))[0]
    while near + 1 < r.size and r[near + 1] >= r[near]:
        near += 1
    best = int(near)
    centre = int(lags[best]) * q
    cand = np.arange(max(1, centre - 2 * q), min(n // 2, centre + 2 * q) + 1)
    rf = _lag_correlations(centred(x), cand)
    return int(cand[int(np.argmax(rf))]), float(rf.max())


def _window(x: NDArray, n_per: int, commanded: bool = False) -> tuple[int, int] | None:
    """(first sample, whole periods) of the longest window where x repeats itself, of at least 2 periods; x the
    logged command (`commanded`: no noise) or the measured position."""
    diff = x[n_per:] - x[:-n_per]
    mis = np.einsum("ij,ij->i", diff, diff)
    tot = np.einsum("ij,ij->i", x[n_per:], x[n_per:]) + np.einsum("ij,ij->i", x[:-n_per], x[:-n_per])
    w = max(1, n_per // 10)
    cm, ct = (np.concatenate([[0.0], np.cumsum(v)]) for v in (mis, tot))
    local = ct[w:] - ct[:-w]
    ratio = (cm[w:] - cm[:-w]) / np.maximum(local, np.finfo(float).tiny)
    # and where the input is there at all: a logged command is exactly 0 before the perturbation, which repeats too
    good = np.concatenate([[False], (ratio <= MAX_MISMATCH) & (local >= MIN_LEVEL * local.max()), [False]])
    edges = np.flatnonzero(np.diff(good.astype(np.int8)))
    runs = edges.reshape(-1, 2)
    if not runs.size:
        return None
    lo, hi = runs[np.argmax(runs[:, 1] - runs[:, 0])]
    lo, hi = int(lo), int(hi) - 1 + w + n_per  # average j is over the pairs j..j+w-1: the run's pairs, + a period
    periods = (hi - lo) // n_per
    if periods < 2:
        return None
    if not commanded:  # centred in the run, which reaches about as far into either taper
        start = int(np.clip(lo + ((hi - lo) - periods * n_per) // 2, 0, x.shape[0] - periods * n_per))
        return start, int(periods)
    # a logged command, without noise: the window of whole periods in the run whose own pairs (x_t, x_(t+N))
    # mismatch the least, C(s) - C(lo) = sum over lo <= t < s of (mis[t + (P - 1) N] - mis[t]). Centred, it
    # began 30-64 ms into a fade on 5 of 60 records of an independent generator, whose lines then leaked into the
    # bins between them (a noise-free command has no floor to hide it) and lost their ownership
    last = min(hi, x.shape[0]) - periods * n_per
    shift = mis[lo + (periods - 1) * n_per : last + (periods - 1) * n_per] - mis[lo:last]
    coarse = int(np.argmin(np.concatenate([[0.0], np.cumsum(shift)])))
    # again from 50 samples before it: the sum from lo carries the tapers' large mismatch, whose rounding hid the
    # last samples of a fade (2 of them on the package's own command, logged at the workspace's offset)
    a, b = max(0, coarse - 50), min(shift.size, coarse + 50)
    fine = np.concatenate([[0.0], np.cumsum(shift[a:b])])
    return lo + a + int(np.argmin(fine)), int(periods)


def _reference(recording: Recording) -> NDArray:
    """The input the period is looked for in: the logged command (no noise), else the measured position."""
    return np.asarray(recording.commanded if recording.commanded is not None else recording.position, dtype=float)


def periodic_input(recording: Recording) -> tuple[int, tuple[int, int]] | None:
    """(samples per period, (first sample, whole periods) of the window where it repeats) when the recording's
    input (the command, else the position) repeats itself for at least 2 whole periods (module docstring,
    steps 1 and 2), else None."""
    ref = _reference(recording)
    found = _period(ref, recording.rate)
    if found is None:
        return None
    window = _window(ref, found[0], commanded=recording.commanded is not None)
    return None if window is None else (found[0], window)


def detect_multisine(recording: Recording) -> tuple[dict[str, Any] | None, str]:
    """(lines, reason): the lines dict of `ident.frequency.lines.multisine_lines` found from the data (with
    'window': (first sample, periods) unless the file labels the hold, and 'detected': True), or None and
    why not ('' when the input is not periodic)."""
    found = periodic_input(recording)
    if found is None:
        return None, ""
    n_per, (start, periods) = found
    fs = recording.rate
    ref = _reference(recording)
    d = ref.shape[1]
    labelled = recording.phase is not None and np.any(recording.phase == "hold")
    if labelled:  # the file's own hold, as the lines will take it
        try:
            start, _, periods = _full_strength(recording, {"period": n_per / fs}, recording.source)
        except RecordingError:
            return None, f"it repeats every {n_per / fs:g} s, but its hold holds fewer than 2 whole periods"
    seg = ref[start : start + n_per * periods]
    spec = np.fft.rfft(seg - seg.mean(axis=0), axis=0)
    power = spec.real**2 + spec.imag**2
    n_bins = power.shape[0]
    harmonic = np.zeros(n_bins, dtype=bool)
    harmonic[::periods] = True
    # the median of the other bins; for a noise-free command, 1e-10 of the largest line (rounding)
    floor = np.maximum(np.median(power[~harmonic], axis=0), 1e-10 * power.max(axis=0))
    k = np.arange(periods, n_bins - 1, periods)  # candidate lines (not DC, not Nyquist)
    p = power[k]
    excited = np.any(p > LINE_SNR * np.maximum(floor, np.finfo(float).tiny), axis=1)
    k, p = k[excited], p[excited]
    owner = np.argmax(p, axis=1)
    top = p[np.arange(k.size), owner]
    rest = np.where(np.arange(d)[None, :] == owner[:, None], 0.0, p).max(axis=1) if d > 1 else np.zeros(k.size)
    period_s = float(f"{n_per / fs:.9g}")  # the rate's rounding off: a line at 10 Hz stays in a band that ends there
    if np.any(top < DOMINANCE * rest):
        return None, (f"it repeats every {period_s:g} s, but excites several axes at the same frequencies (the lines "
                      "estimator needs each axis on its own lines)")
    axes = AXES[:d]
    lines: dict[str, Any] = {"period": period_s, "axes": axes, "start": start / fs, "detected": True}
    for i, a in enumerate(axes):
        lines[a] = (k[owner == i] // periods) / period_s
        if lines[a].size < 2:
            return None, f"it repeats every {period_s:g} s, but axis {a} has {lines[a].size} excited line(s)"
    if not labelled:
        lines["window"] = (int(start), int(periods))
    return lines, ""

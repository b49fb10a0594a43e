"""The d x d impedance (d = 1, 2 or 3) of a multisine recording at its excited lines.

The project's multisine gives each axis its own harmonics of 1/T (`protocols.multisine`: axis j the k with
k mod d = (j + 1) mod d; in the plane x the odd and y the even ones, for one coordinate every one), so each
line measures one column of Z: at a line k of axis a,

    F_k = -Z_a(f_k) D_a,k - sum_(b != a) Z_b(f_k) D_b,k + N_k,

with D_b,k only noise or what a compliant servo lets the force move. The a column is
Z_a(f_k) = -(F_k + sum_b Z~_b(f_k) D_b,k) / D_a,k, where Z~_b is the b column linearly interpolated from the
neighbouring b lines (two passes: the first without the correction). The DFT is taken over the whole
periods at full strength (`phase == "hold"`), so a line falls on one bin and nothing leaks between lines;
at a line the command's ratio cancels, so the command as instrument gives the same estimate.

Noise: between the lines lie P - 1 bins (P periods) that the perturbation does not excite, where the
residual R_j = F_j + Z(f_j) D_j is noise alone (force noise, and the encoder noise times Z). The noise
power of force row i at a line is the mean |R_i|^2 over its `NOISE_BINS` nearest such bins, sigma_i^2,
with 2 `NOISE_BINS` real df. A measured element has Var = sigma_i^2 / |D_a,k|^2 (first order; for a
circular complex error the mean of 1 / (D + n) is 1 / D while |n| < |D|, so the ratio is unbiased), an
interpolated one w_l^2 Var_l + w_r^2 Var_r; both give the F(2, 2 `NOISE_BINS`) discs of `FrfFit.bands`.
Linear interpolation errs by |Z''| h^2 / 8 at the midpoint (h the line spacing of the other axis, d / T), 0.6 N/m
for M = 1.5 kg and 0.1 Hz lines. Coherence of row i at a line: 1 - sigma_i^2 / |F_i,k|^2, the share of the
force at that frequency that the displacements explain (the multiple coherence of that row), (n_lines, d).

`NOISE_BINS` is 24 (48 df): with 8, the noise powers' own scatter made the mean |Z^ - Z|^2 / Var 1.14
(nu / (nu - 2) for nu = 16) and the parametric SEs 10-30 % short (z RMS 1.15-1.29 over 100 records at
0.2 N); with 24 these are 1.02-1.06 and 0.97-1.14.

Parametric fit: each element from its measured column only (independent lines, circular errors), by
weighted least squares of Z = K + jwB - w^2 M on the real and imaginary parts with weights 2 / Var;
Cov = (X^T W X)^-1, whose df are the real df of the noise bins behind the band's lines. The elements'
estimates are independent (a column's rows carry independent force noise, a row's columns other lines),
so Cov(vec K) is diagonal.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocols.errors import DesignError, RecordingError
from protocols.recording import AXES, Recording

__all__ = ["multisine_lines", "NOISE_BINS"]

#: Non-excited bins nearest to a line whose mean power is its noise power.
NOISE_BINS = 24


def multisine_lines(recording: Recording) -> dict[str, Any] | None:
    """The multisine's period and excited frequencies (Hz) per axis ('x', 'y', 'z': the recording's d axes,
    listed under 'axes') from the recording's protocol metadata, or None when the recording is not a
    multisine (of as many axes as the recording)."""
    proto = recording.metadata.get("protocol") if isinstance(recording.metadata, dict) else None
    if not isinstance(proto, dict) or proto.get("protocol") != "multisine":
        return None
    axes = AXES[: recording.position.shape[1]]
    try:
        freqs = proto["frequencies_hz"]
        if set(freqs) != set(axes):
            return None
        out = {"period": float(proto["period_s"]), "axes": axes, "start": float(proto.get("baseline_s", 0.0))
               + float(proto.get("taper_s", 0.0))}
        out.update({a: np.asarray(freqs[a], dtype=float).reshape(-1) for a in axes})
    except (KeyError, TypeError, ValueError):
        return None
    return out if all(out[a].size >= 2 for a in axes) and out["period"] > 0 else None


def _full_strength(recording: Recording, lines: dict, src: str) -> tuple[int, int, int]:
    """(first sample, samples per period, whole periods) of the full-strength window."""
    fs = recording.rate
    n_per = int(round(lines["period"] * fs))
    if abs(n_per - lines["period"] * fs) > 1e-3 * n_per:
        raise RecordingError(f"{src}: the multisine's period ({lines['period']:g} s) is not a whole number of "
                             f"samples at {fs:g} Hz; use --spectrum welch")
    if "window" in lines:  # found in the data (`ident.frequency.periodic`)
        start, periods = lines["window"]
        return int(start), n_per, int(periods)
    if recording.phase is not None and np.any(recording.phase == "hold"):
        hold = np.flatnonzero(recording.phase == "hold")
        breaks = np.flatnonzero(np.diff(hold) != 1)
        start, length = int(hold[0]), int(hold[breaks[0]] - hold[0] + 1 if breaks.size else hold.size)
    else:
        start = int(round(lines["start"] * fs))
        length = recording.t.size - start
    periods = length // n_per
    if periods < 2:
        raise RecordingError(f"{src}: {periods} whole period(s) of the multisine at full strength; its noise is "
                             "measured between the lines of at least 2 (use --spectrum welch)")
    return start, n_per, periods


def _interp(f_to: NDArray, f_from: NDArray, values: NDArray) -> NDArray:
    """Complex linear interpolation of values (n_from, d) at f_to, clamped at the ends."""
    return np.stack([np.interp(f_to, f_from, values[:, i].real) + 1j * np.interp(f_to, f_from, values[:, i].imag)
                     for i in range(values.shape[1])], axis=1)


def _weights(f_to: NDArray, f_from: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Left neighbour index and the linear interpolation weights (left, right) of f_to among f_from."""
    right = np.clip(np.searchsorted(f_from, f_to), 1, f_from.size - 1)
    left = right - 1
    w_r = (f_to - f_from[left]) / (f_from[right] - f_from[left])
    return left, 1.0 - w_r, w_r


def line_impedance(recording: Recording, lines: dict, src: str) -> dict[str, Any]:
    """Z, its variance and the coherence at the lines (module docstring), and each column's own
    measurements (frequency, Z column, variance) for the parametric fit."""
    start, n_per, periods = _full_strength(recording, lines, src)
    axes = lines["axes"]
    d = len(axes)
    seg = slice(start, start + n_per * periods)
    disp = recording.position[seg] - recording.position[seg].mean(axis=0)
    f = recording.force[seg] - recording.force[seg].mean(axis=0)
    D, F = np.fft.rfft(disp, axis=0), np.fft.rfft(f, axis=0)
    n_bins = D.shape[0]
    freq_of = lambda b: b / (periods * lines["period"])  # noqa: E731
    bins = {a: np.round(lines[a] * lines["period"]).astype(int) * periods for a in axes}
    if any(np.any(b >= n_bins - 1) or np.any(b < 1) for b in bins.values()):
        raise DesignError(f"{src}: the multisine's lines lie outside the recording's band")
    excited = np.zeros(n_bins, dtype=bool)
    excited[0] = True
    for a in axes:
        excited[bins[a]] = True
    fq = {a: freq_of(bins[a]) for a in axes}
    col = {a: -F[bins[a]] / D[bins[a], i][:, None] for i, a in enumerate(axes)}
    for _ in range(2 if d > 1 else 0):  # the other columns' force at each line, from their interpolation
        col = {a: -(F[bins[a]] + sum(_interp(fq[a], fq[o], col[o]) * D[bins[a], j][:, None]
                                     for j, o in enumerate(axes) if o != a)) / D[bins[a], i][:, None]
               for i, a in enumerate(axes)}
    # noise power per force row at every bin, from the nearest non-excited bins' residuals
    quiet = np.flatnonzero(~excited)
    if quiet.size < NOISE_BINS:
        raise RecordingError(f"{src}: too few bins between the multisine's lines to measure its noise")
    fj = freq_of(quiet)
    resid = F[quiet] + sum(_interp(fj, fq[a], col[a]) * D[quiet, j][:, None] for j, a in enumerate(axes))
    power = np.abs(resid) ** 2

    def noise_at(b: NDArray) -> tuple[NDArray, NDArray]:
        near = np.argsort(np.abs(quiet[None, :] - b[:, None]), axis=1, kind="stable")[:, :NOISE_BINS]
        return power[near].mean(axis=1), near  # (len(b), d)

    own = {}
    for i, a in enumerate(axes):
        sig, near = noise_at(bins[a])
        own[a] = (fq[a], col[a], sig / np.abs(D[bins[a], i])[:, None] ** 2, near, np.abs(F[bins[a]]) ** 2, sig)
    lo_f, hi_f = max(fq[a][0] for a in axes), min(fq[a][-1] for a in axes)
    rows = []
    for i, a in enumerate(axes):
        keep = (fq[a] >= lo_f) & (fq[a] <= hi_f)
        f_a = fq[a][keep]
        z = np.zeros((f_a.size, d, d), dtype=complex)
        var = np.zeros((f_a.size, d, d))
        z[:, :, i] = col[a][keep]
        var[:, :, i] = own[a][2][keep]
        for j, o in enumerate(axes):
            if o == a:
                continue
            left, w_l, w_r = _weights(f_a, fq[o])
            z[:, :, j] = _interp(f_a, fq[o], col[o])
            var[:, :, j] = w_l[:, None] ** 2 * own[o][2][left] + w_r[:, None] ** 2 * own[o][2][left + 1]
        coh = np.clip(1.0 - own[a][5][keep] / np.maximum(own[a][4][keep], np.finfo(float).tiny), 0.0, 1.0)
        rows.append((f_a, z, var, coh))
    f_all = np.concatenate([r[0] for r in rows])
    order = np.argsort(f_all, kind="stable")
    return {"frequencies": f_all[order], "impedance": np.concatenate([r[1] for r in rows])[order],
            "variance": np.concatenate([r[2] for r in rows])[order],
            "coherence": np.concatenate([r[3] for r in rows])[order], "own": own, "periods": periods,
            "quiet": quiet}


def fit_lines_kbm(own: dict, band: tuple[float, float], quiet: NDArray, src: str):
    """K, B, M (d, d) each with SEs, and the df, from each column's measured lines in the band (the
    elements' estimates are independent: module docstring)."""
    axes = list(own)
    d = len(axes)
    est, se = np.zeros((3, d, d)), np.zeros((3, d, d))
    used = set()
    for a_idx, a in enumerate(axes):
        f_a, col, var, near, _, _ = own[a]
        sel = (f_a >= band[0]) & (f_a <= band[1])
        if sel.sum() < 3:
            raise DesignError(f"{src}: the band {band[0]:g}-{band[1]:g} Hz holds {sel.sum()} of the multisine's "
                              f"{a} lines; at least 3 are needed")
        used.update(quiet[near[sel]].ravel().tolist())
        w = 2 * np.pi * f_a[sel]
        X = np.zeros((2 * w.size, 3))
        X[: w.size, 0], X[: w.size, 2], X[w.size :, 1] = 1.0, -(w**2), w
        for i in range(d):
            y = np.concatenate([col[sel, i].real, col[sel, i].imag])
            wt = np.tile(2.0 / np.maximum(var[sel, i], 1e-300), 2)
            c = np.linalg.inv((X.T * wt) @ X)
            est[:, i, a_idx] = c @ ((X.T * wt) @ y)
            se[:, i, a_idx] = np.sqrt(np.diag(c))
    return est, se, float(2 * len(used))

"""Nonparametric d x d impedance (d = 1, 2 or 3 coordinates; a joint's torque over its angle for d = 1):
frequency response with coherence, then K, B, M fitted to it.

A multisine is evaluated at its excited lines instead (`spectrum`, `ident.frequency.lines`); below, Welch.

Sign: Z(jw) = -F(jw) D(jw)^-1, so Z = K + jwB - w^2 M for a linear subject
(F the force the hand exerts, D the displacement).

Spectra (Welch, as scipy.signal.csd computes them: Hann window, 50 % overlap,
`segment` s segments, linear detrending of each segment; each channel's
segments are transformed once and every cross-spectrum averaged from them,
`_cross_spectra`): with G_ab[j, i] = csd(a_j, b_i)
(= E[conj(A_j) B_i]), the direct estimate is Z^T = -G_dd^-1 G_df and, with an
instrument r (the commanded displacement, `instrument="command"`), Z^T =
-G_rd^-1 G_rf: the command is independent of the force noise that a compliant
servo feeds back into the position, so the instrumented estimate is not
biased by that feedback (the direct one is pulled towards minus the servo's
impedance wherever the noise moves the handle).

Coherence: the multiple coherence of force row i with all d displacements,
gamma_i^2 = c^H G_dd^-1 c / G_ff,ii with c = G_df[:, i] (for d = 1 the ordinary coherence), (n_f, d).

Bands (Bendat & Piersol, Random Data, multiple-input/single-output random
errors; equivalently complex least squares over the segments' DFTs): with
n_d the equivalent number of independent averages (Welch 1967, from the
window's overlap correlation) and q = d inputs,

    Var(Z_ik) = (1 - gamma_i^2) G_ff,ii [G_dd^-1]_kk / (n_d - q),

estimated with 2 (n_d - q) real df, so |Z^_ik - Z_ik|^2 / Var^ ~ F(2, 2 (n_d - q))
and the (1 - alpha) region is the disc of radius
r = sqrt(Var^ F_(1 - alpha)(2, 2 (n_d - q))); `impedance_lo` / `_hi` are
|Z^| -/+ r. With the instrument the same formula is used with the coherence
between force and command (an approximation; the instrument's efficiency
enters through it).

Parametric fit over the band (`band`, Hz), on every third frequency (n_b bins),
where Hann-windowed bins are practically uncorrelated (correlation 2/3 at one
bin, 1/6 at two, 0 at three). The window's leakage is modelled exactly: within a
segment F = -(K d + B v + M a), and for a window w vanishing at its ends,
integration by parts gives V_w = jw D_w - D_w' and A_w = (jw)^2 D_w - 2 jw D_w' +
D_w'' (D_w' the displacement's segment under the window's time derivative), so
the raw estimate is Z^ = Z - (B + 2 jw M) P1^T + M P2^T with P_k = G_rd^-1 G_rd(k),
G_rd(k) the reference against the displacement under the k-th derivative of the
window. That is linear in K, B, M; each force row's 3d parameters are fitted to
its d elements by weighted least squares on the real and imaginary parts
(weights 2 / Var). Without noise the fit is exact (to 1e-6; the first-order
smoothing correction it replaces left 0.1-0.9 %, and more for a rough input
spectrum: on one Butterworth record Byx was 0.16 N s/m off without noise, and 8.8
SE off at 1 N). Var for the fit is then the residual power of the force with the
fitted leakage terms taken out, y_i = F_i - (B_ik + 2 jw M_ik) D'_k + M_ik D''_k, on
the displacement at each bin by that bin's own estimate (least squares, or the
instrument's), over n_d - q (twice): it holds neither the leakage (the
nonparametric Z^'s residual does, and made the SEs 1.15-30 times larger than they
need be) nor the bin's own error (the fitted model's residual does: a bin that erred
got less weight, and B's SE, then scaled by its imaginary parts' residual variance,
came out small: coverage 0.910-0.925 for a joint on the review's generator, 0.943 now).
K's, B's and M's covariance is the fit's (X^T W X)^-1, with the bands' df
(`param_df`, the curl test's; `B_df` is the same). The rows are
fitted one at a time and each entry's SE is its own, so Cov(vec K) is taken
diagonal (K_se^2): across rows that is exact for force noise independent between axes; within a row it leaves out the
correlation that [G_dd^-1]_kl gives the estimates, near zero for inputs
independent between axes. Each of the curl's entries pairs two rows (Kyx - Kxy;
in space K32 - K23, K13 - K31, K21 - K12), so its variance is the two entries'
sum, and in space only the small cross-covariances of its components are left
out (`ident.frequency.kbm.curl_cov_of`). `vaf`: variance of the force
(low-passed at 1.5 x the band's top) accounted for by F0 - K d - B d' - M d''.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal, stats

from protocols.errors import DataWarning, DesignError, RecordingError
from protocols.recording import AXES, Recording

from ..checks import check_excitation, warn_if_force_sign_inverted
from ..lag import warn_if_force_lags
from ..kinematics import filtered_kinematics
from ..text import units_of
from .lines import NOISE_BINS, fit_lines_kbm, line_impedance, multisine_lines
from .periodic import detect_multisine
from .kbm import KbmFitMixin, curl_cov_of

__all__ = ["FrfFit", "fit_frf", "welch_dof", "FRF_INSTRUMENTS", "FRF_SPECTRA", "LEAKAGE_WINDOWS"]

FRF_INSTRUMENTS = ("auto", "command", "none")
#: 'lines': a multisine's excited lines (`ident.frequency.lines`); 'welch': averaged segments; 'auto': lines for a multisine.
FRF_SPECTRA = ("auto", "welch", "lines")
#: Windows for which the leakage identity is exact: cosine sums (their derivatives, by FFT, exact) that vanish at
#: both ends (the boundary terms of the integration by parts)
LEAKAGE_WINDOWS = ("hann", "blackman")


def welch_dof(window: NDArray, step: int, n_segments: int) -> float:
    """Equivalent number of independent averages of a Welch estimate (Welch 1967)."""
    energy = float(np.sum(window**2))
    total = 1.0
    for j in range(1, n_segments):
        shift = j * step
        if shift >= window.size:
            break
        c = float(np.sum(window[: window.size - shift] * window[shift:]) / energy)  # overlap correlation
        total += 2.0 * (1.0 - j / n_segments) * c**2
    return n_segments / total


@dataclass(frozen=True, eq=False)
class FrfFit(KbmFitMixin):
    """Z(jw) (d x d) with coherence and bands, and K, B, M fitted to it over `band_hz`. (`dof` is the df of
    the bands' variance estimate; the number of coordinates is `n_coordinates`.)"""

    frequencies_hz: NDArray[np.float64]
    impedance: NDArray[np.complex128]  # (n_f, d, d)
    impedance_var: NDArray[np.float64]  # (n_f, d, d): E|Z^ - Z|^2
    coherence: NDArray[np.float64]  # (n_f, d): each force row's multiple coherence
    dof: float  # 2 (n_d - q): the real df of the variance estimate
    band_hz: tuple[float, float]
    param_df: float
    instrument: str
    vaf: float
    n_averages: float
    metadata: dict[str, Any] = field(default_factory=dict)
    B_df: float = float("inf")  # df of B's SEs (Welch: `param_df`; module docstring)
    spectrum: str = "welch"  # or "lines": a multisine's excited lines (`ident.frequency.lines`)

    method = "frf"

    @property
    def test_df(self) -> float:
        return self.param_df

    @property
    def B_test_df(self) -> float:
        return self.B_df

    def bands(self, alpha: float = 0.05) -> tuple[NDArray, NDArray]:
        """|Z| -/+ the radius of the (1 - alpha) confidence disc of each element, (n_f, d, d) each."""
        r = np.sqrt(self.impedance_var * stats.f.ppf(1 - alpha, 2, self.dof))
        mag = np.abs(self.impedance)
        return np.maximum(mag - r, 0.0), mag + r

    def to_dict(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> dict[str, Any]:
        lo, hi = self.bands(alpha)
        return {
            **self._kbm_dict(alpha, min_ratio),
            "cov_type": self._cov_text(), "spectrum": self.spectrum,
            "instrument": self.instrument,
            "frequencies_hz": self.frequencies_hz.tolist(),
            "impedance": {"re": self.impedance.real.tolist(), "im": self.impedance.imag.tolist()},
            "impedance_lo": lo.tolist(), "impedance_hi": hi.tolist(), "coherence": self.coherence.tolist(),
            "band_hz": list(self.band_hz), "vaf": self.vaf, "B_df": self.B_df,
        }

    def _cov_text(self) -> str:
        if self.spectrum == "lines":
            found = ", found in the data" if self.metadata.get("multisine_detected") else ""
            return (f"the multisine's excited lines ({self.n_averages:.0f} periods{found}); noise from the {NOISE_BINS} "
                    "nearest non-excited bins; weighted LS on each column's own lines")
        return f"Welch bands, {self.n_averages:.1f} equivalent averages; weighted LS over every third bin"

    def minus_calibration(self, empty: "FrfFit") -> "FrfFit":
        """This fit minus an empty-handle calibration's (`ident.robot.subtract_calibration`)."""
        import dataclasses

        from ..inference import satterthwaite_sum_df
        from .kbm import curl_df_minus, kbm_minus

        if self.frequencies_hz.shape != empty.frequencies_hz.shape or not np.allclose(self.frequencies_hz,
                                                                                       empty.frequencies_hz):
            raise DesignError("the calibration's frequencies differ from the subject's; use the same --segment "
                              "and sampling rate")
        dof = float(satterthwaite_sum_df(np.median(self.impedance_var), self.dof, np.median(empty.impedance_var),
                                         empty.dof))
        pdf = curl_df_minus(self, self.param_df, empty, empty.param_df)
        bdf = float(satterthwaite_sum_df(np.median(self.B_se**2), self.B_df, np.median(empty.B_se**2), empty.B_df))
        return dataclasses.replace(
            self, impedance=self.impedance - empty.impedance, impedance_var=self.impedance_var + empty.impedance_var,
            dof=dof, param_df=pdf, B_df=bdf, metadata={**self.metadata, "calibration": empty.source},
            **kbm_minus(self, empty))

    def without_handle_mass(self, mass: float) -> "FrfFit":
        """This fit with a handle of `mass` kg removed from M and Z (`ident.robot.remove_handle_mass`)."""
        import dataclasses

        eye = np.eye(self.n_coordinates)
        w2 = (2 * np.pi * self.frequencies_hz) ** 2
        return dataclasses.replace(self, M=self.M - mass * eye, metadata={**self.metadata, "handle_mass_kg": mass},
                                   impedance=self.impedance + w2[:, None, None] * mass * eye)

    def coherence_text(self) -> str:
        """'coherence in the band: x a-b, y c-d[, z e-f]' (each force row's range), or '... a-b' for d = 1."""
        sel = (self.frequencies_hz >= self.band_hz[0]) & (self.frequencies_hz <= self.band_hz[1])
        coh = self.coherence[sel] if sel.any() else self.coherence
        ranges = [f"{coh[:, i].min():.2f}-{coh[:, i].max():.2f}" for i in range(coh.shape[1])]
        if len(ranges) == 1:
            return f"coherence in the band {ranges[0]}"
        return "coherence in the band: " + ", ".join(f"{a} {r}" for a, r in zip(AXES, ranges))

    def summary(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
        how = (f"excited lines of {self.n_averages:.0f} periods" if self.spectrum == "lines" else
               f"Welch, {self.n_averages:.1f} equivalent averages")
        unit = units_of(self.coordinates)
        lines = [self._kbm_head("frequency-response"),
                 f"Z = -F/D in {unit['K']} ({self.n_coordinates} x {self.n_coordinates}); {how}; "
                 f"instrument: {self.instrument}; "
                 f"K, B, M fitted over {self.band_hz[0]:g}-{self.band_hz[1]:g} Hz; VAF {self.vaf:.1f} %",
                 self.coherence_text(), f"covariance: {self._cov_text()}", ""]
        return "\n".join(lines + self._kbm_lines(alpha, min_ratio))


#: Welch segments transformed together: bounds the working memory to a few times this many segments' samples.
_SEGMENT_BLOCK = 32


def _cross_spectra(x, fs: float, nperseg: int, noverlap: int, window: str, detrend: str = "constant",
                   moments: slice | None = None):
    """Every cross-spectrum of the columns of x (n, c), or of a list of (n, c_k) arrays taken side by side (no
    copy of them all is made): (frequencies, G (n_f, c, c)), G[f, j, i] = scipy.signal.csd(x_j, x_i)'s
    one-sided density (Welch: each segment detrended as `detrend` says, the window, mean over segments). Each
    channel's segments are transformed once, a block of segments at a time, where a csd call per pair transforms
    both of its channels again.

    `moments`: the columns whose segments are also transformed under the window's first and second time
    derivatives w', w'' (1/s, 1/s^2), appended as further channels: G is then (n_f, c + 2 m, c + 2 m), the
    channels x under w, then those m under w', then under w'' (`fit_frf`'s leakage terms)."""
    parts = [np.asarray(a) for a in (x if isinstance(x, (list, tuple)) else [x])]
    parts = [a[:, None] if a.ndim == 1 else a for a in parts]
    c = sum(a.shape[1] for a in parts)
    win = signal.get_window(window, nperseg)
    step = nperseg - noverlap
    views = [np.lib.stride_tricks.sliding_window_view(a, nperseg, axis=0)[::step] for a in parts]  # (n_seg, c_k, nperseg)
    n_seg = views[0].shape[0]
    weight = np.full(nperseg // 2 + 1, 2.0)  # one-sided: every bin but 0 (and Nyquist, for an even length) twice
    weight[0] = 1.0
    if nperseg % 2 == 0:
        weight[-1] = 1.0
    scale = weight / (fs * np.sum(win**2) * n_seg)
    if moments is not None:
        # the periodic window's derivatives, exact for a trigonometric polynomial such as the Hann window
        omega = 2j * np.pi * np.fft.rfftfreq(nperseg, 1.0 / fs)
        w1, w2 = (np.fft.irfft(omega**k * np.fft.rfft(win), nperseg) for k in (1, 2))
        c += 2 * len(range(c)[moments])
    total = np.zeros((weight.size, c, c), dtype=complex)
    for lo in range(0, n_seg, _SEGMENT_BLOCK):
        block = signal.detrend(np.concatenate([v[lo:lo + _SEGMENT_BLOCK] for v in views], axis=1), type=detrend,
                               axis=-1)
        spec = np.fft.rfft(block * win, axis=-1)
        if moments is not None:
            spec = np.concatenate([spec] + [np.fft.rfft(block[:, moments] * wk, axis=-1) for wk in (w1, w2)], axis=1)
        per_f = np.ascontiguousarray(spec.transpose(2, 0, 1))  # (f, s, c): a product per bin, 3.5x einsum's speed
        total += np.matmul(per_f.conj().transpose(0, 2, 1), per_f)
    return np.fft.rfftfreq(nperseg, 1.0 / fs), total * scale[:, None, None]


def fit_frf(recording: Recording, *, segment: float = 4.0, overlap: float = 0.5, window: str = "hann",
            band: tuple[float, float] = (0.5, 10.0), instrument: str = "auto", spectrum: str = "auto") -> FrfFit:
    """d x d impedance of a recording (d = `recording.dof`) by Welch cross-spectra, or at a multisine's lines,
    and K, B, M fitted to it (module docstring).

    Parameters
    ----------
    segment : float
        Welch segment length, s (default 4: 0.25 Hz resolution).
    overlap : float
        Fraction of a segment shared with the next (default 0.5).
    band : (float, float)
        Frequencies (Hz) over which K, B, M are fitted (default 0.5-10).
    instrument : {'auto', 'command', 'none'}
        The commanded displacement as instrument (auto: when the recording has one).
    spectrum : {'auto', 'welch', 'lines'}
        'lines': at a multisine's excited frequencies (`ident.frequency.lines`; its protocol metadata names
        them); 'welch': averaged segments (`segment`, `overlap`, `window`); 'auto' (default): lines for a
        multisine (of at least 2 whole periods at full strength), else Welch.
    """
    if spectrum not in FRF_SPECTRA:
        raise DesignError(f"invalid value for the 'spectrum' parameter: expected one of {', '.join(FRF_SPECTRA)}, "
                          f"but got {spectrum!r}")
    if instrument not in FRF_INSTRUMENTS:
        raise DesignError(f"invalid value for the 'instrument' parameter: expected one of "
                          f"{', '.join(FRF_INSTRUMENTS)}, but got {instrument!r}")
    lo_hz, hi_hz = (float(band[0]), float(band[1]))
    if not (np.isfinite(lo_hz) and np.isfinite(hi_hz) and 0 <= lo_hz < hi_hz):
        raise DesignError(f"invalid value for the 'band' parameter: expected 0 <= low < high Hz, but got {band!r}")
    if not 0 <= overlap < 1:
        raise DesignError(f"invalid value for the 'overlap' parameter: expected in [0, 1), but got {overlap!r}")
    check_excitation(recording)
    src = recording.source
    if instrument == "command" and recording.commanded is None:
        raise RecordingError(f"{src}: --instrument command needs the commanded position (x_cmd, y_cmd or --schedule)")
    use = "command" if instrument == "command" or (instrument == "auto" and recording.commanded is not None) else "none"
    lines = None if spectrum == "welch" else multisine_lines(recording)
    found, why = (None, "") if lines is not None else detect_multisine(recording)  # a file that lost the metadata
    if spectrum != "welch" and lines is None:
        lines = found
    if spectrum == "lines" and lines is None:
        raise DesignError(f"{src}: --spectrum lines needs a multisine recording (its protocol metadata names the lines, "
                          f"or its displacement repeats with each axis on its own lines){'; ' + why if why else ''}")
    if lines is not None:
        try:
            return _checked(_fit_lines(recording, lines, (lo_hz, hi_hz), use), recording)
        except RecordingError:
            if spectrum == "lines":
                raise  # 'auto': a multisine that cannot be read at its lines (one period...) goes to Welch
    if spectrum == "welch" and found is not None:  # measured: z RMS up to 1.36, at its lines 0.96-1.23
        warnings.warn(f"{src}: the input is a multisine with each axis on its own lines; Welch's SEs of such an input "
                      "were up to a quarter small (B's z RMS 1.36): fit it at its lines (--spectrum auto or lines)",
                      DataWarning, stacklevel=2)
    fs = recording.rate
    nperseg = int(round(segment * fs))
    n = recording.t.size
    if nperseg < 16 or n < 4 * nperseg:
        raise RecordingError(f"{src}: {n / fs:.1f} s is too short for {segment:g} s segments (at least 4 segments); "
                             "use a shorter --segment")
    if hi_hz > fs / 2 or hi_hz * segment < 4:
        raise DesignError(f"invalid value for the 'band' parameter: the band must lie below {fs / 2:g} Hz and hold at "
                          f"least 4 bins of {1 / segment:g} Hz")
    noverlap = int(round(overlap * nperseg))
    # each segment is detrended, so the channels need no mean removed first (and are not copied)
    channels = [recording.position, recording.force] + ([recording.commanded] if use == "command" else [])
    d = recording.position.shape[1]
    pos, frc, cmd = slice(0, d), slice(d, 2 * d), slice(2 * d, 3 * d)
    if window not in LEAKAGE_WINDOWS:
        raise DesignError(f"invalid value for the 'window' parameter: the frf's exact leakage terms need a window "
                          f"that is a cosine sum vanishing at its ends ({', '.join(LEAKAGE_WINDOWS)}), but got "
                          f"{window!r}")
    win = signal.get_window(window, nperseg)
    # displacement, force, command: d each; G1, G2 the reference channels against the displacement's segments
    # under the window's derivatives
    freqs, G = _cross_spectra(channels, fs, nperseg, noverlap, window, moments=pos)
    c = len(channels) * d
    dw1, dw2 = slice(c, c + d), slice(c + d, c + 2 * d)
    G_dd, G_df, G_ff = G[:, pos, pos], G[:, pos, frc], G[:, frc, frc]
    keep = freqs > 0
    ref_rows = cmd if use == "command" else pos
    G1, G2 = G[keep, ref_rows, dw1], G[keep, ref_rows, dw2]
    freqs, G_dd, G_df, G_ff = freqs[keep], G_dd[keep], G_df[keep], G_ff[keep]
    step = nperseg - noverlap
    n_seg = 1 + (n - nperseg) // step
    n_d = welch_dof(win, step, n_seg)
    if use == "command":
        G_rd, G_rf, G_rr = G[keep, cmd, pos], G[keep, cmd, frc], G[keep, cmd, cmd]
        Zt = -np.linalg.solve(G_rd, G_rf)
        ref, cross = G_rr, G_rf
        # Var of the IV estimate: residual force power times [G_rd^-1 G_rr G_rd^-H]_kk / (n_d - q)
        Ginv = np.linalg.inv(G_rd)
        gain = np.einsum("fkj,fjl,fml->fkm", Ginv, G_rr, Ginv.conj()).real
    else:
        Zt = -np.linalg.solve(G_dd, G_df)
        ref, cross = G_dd, G_df
        gain = np.linalg.inv(G_dd).real
    Z = np.transpose(Zt, (0, 2, 1))  # Z[f, i, k]
    # coherence of each force row with the reference inputs (the displacement, or the command)
    refinv = np.linalg.inv(ref)
    explained = np.einsum("fji,fjk,fki->fi", cross.conj(), refinv, cross).real
    power = np.einsum("fii->fi", G_ff).real
    coh = np.clip(explained / power, 0.0, 1.0)
    # residual force power per row, E|F_i + sum_k Z_ik D_k|^2, from the spectra and the estimate
    resid = np.maximum(power + 2 * np.einsum("fik,fki->fi", Z, G_df.conj()).real
                       + np.einsum("fik,fkl,fil->fi", Z.conj(), G_dd, Z).real, 0.0)
    q = d
    if n_d <= q + 1:
        raise RecordingError(f"{src}: {n_d:.1f} equivalent averages; at least 4 are needed (a longer record)")
    var = resid[:, :, None] * np.einsum("fkk->fk", gain)[:, None, :] / (n_d - q)
    dof = 2.0 * (n_d - q)
    # parametric fit over the band, every third bin
    in_band = np.flatnonzero((freqs >= lo_hz) & (freqs <= hi_hz))[::3]
    if in_band.size < 3:
        raise DesignError(f"the band {lo_hz:g}-{hi_hz:g} Hz holds {in_band.size} independent bins; at least 3 are needed")
    # Leakage, exactly: within a segment F = -(K d + B v + M a), and for a window vanishing at its ends the
    # windowed transforms obey V_w = jw D_w - D_w' and A_w = (jw)^2 D_w - 2 jw D_w' + D_w'' (by parts), so
    # Z^ = Z - (B + 2 jw M) P1^T + M P2^T with P_k = G_rd^-1 G_rd(k), G_rd(k) the reference against the
    # displacement under the window's k-th derivative. The mean of each segment is removed (a line would
    # break the identity; with the mean, a band from the first bin is exact to 1e-6 too). Each force row's 3d
    # parameters are fitted jointly to its d elements on the real and imaginary parts (weights 2 / Var)
    solve_ref = G_rd if use == "command" else G_dd
    P1 = np.linalg.solve(solve_ref[in_band], G1[in_band])  # (n_b, d, d): [k, l]
    P2 = np.linalg.solve(solve_ref[in_band], G2[in_band])
    f_b = freqs[in_band]
    jw = (2j * np.pi * f_b)[:, None, None]
    eye = np.eye(d)[None]
    # regressors of Z^_ik on (K_il, B_il, M_il) over l: (n_b, k, l) each
    reg = [np.broadcast_to(eye, P1.shape).astype(complex), jw * eye - P1, jw**2 * eye - 2 * jw * P1 + P2]
    design = np.concatenate(reg, axis=2)  # (n_b, k, 3d): columns K_i., B_i., M_i.
    X = np.concatenate([design.real, design.imag], axis=0).reshape(-1, 3 * d)  # rows (part, f, k)
    ext = G[keep][in_band]  # (n_b, c + 2d, c + 2d)

    def fitted(var_b):
        est = np.zeros((3, d, d))
        cov = np.zeros((3, 3, d, d))
        for i in range(d):
            zi = Z[in_band, i, :]  # (n_b, k)
            y = np.concatenate([zi.real, zi.imag], axis=0).reshape(-1)
            wt = np.tile(2.0 / np.maximum(var_b[:, i, :], 1e-300), (2, 1)).reshape(-1)
            xtw = X.T * wt
            inv = np.linalg.inv(xtw @ X)
            theta = inv @ (xtw @ y)
            est[:, i, :] = theta.reshape(3, d)
            for k in range(d):
                sub = np.ix_([k, d + k, 2 * d + k], [k, d + k, 2 * d + k])
                cov[:, :, i, k] = inv[sub]
        return est, cov

    # The residual force power that sets the weights and SEs is first the nonparametric estimate's, which
    # holds the leakage the identity models; then that of the force with the fitted leakage terms taken out,
    # y_i = F_i - (B_ik + 2 jw M_ik) D'_k + M_ik D''_k, on the displacement at each bin by the bin's own
    # estimate (least squares, or the instrument's), with the nonparametric one's n_d - q df (twice). Not the
    # fitted model's residual F_i + Z_fit D + ...: that holds the bin's own error in Z^, so a bin that erred
    # got less weight and the residual variance that scales B's SE came out small (1-D, 15 segments: Bxx's
    # z RMS 1.32 against t(12)'s 1.10, coverage 0.910)
    est, cov = fitted(var[in_band])
    for _ in range(2):
        Kf, Bf, Mf = est
        u = np.zeros((f_b.size, d, c + 2 * d), dtype=complex)
        u[:, :, frc] = np.eye(d)
        u[:, :, dw1] = -(Bf + 2 * jw * Mf)
        u[:, :, dw2] = Mf
        # E[R_k* y_i] = sum_l ext[R_k, l] u_il, and y_i's coefficients on D at the bin b_i = E[R* D]^-1 E[R* y_i]
        ry = np.einsum("fkl,fil->fki", ext[:, ref_rows, :], u)
        u[:, :, pos] = -np.transpose(np.linalg.solve(solve_ref[in_band], ry), (0, 2, 1))
        power_b = np.maximum(np.einsum("fij,fjl,fil->fi", u.conj(), ext, u).real, 0.0)
        est, cov = fitted(power_b[:, :, None] * np.einsum("fkk->fk", gain[in_band])[:, None, :] / (n_d - q))
    K, B, M = est
    se = np.sqrt(np.stack([cov[j, j] for j in range(3)]))
    curl_cov = curl_cov_of(np.diag(cov[0, 0].reshape(-1)))  # elements fitted one at a time (module docstring)
    vaf = _vaf(recording, K, B, M, cutoff=min(1.5 * hi_hz, 0.45 * fs))
    return _checked(FrfFit(frequencies_hz=freqs, impedance=Z, impedance_var=var, coherence=coh, dof=dof,
                  band_hz=(lo_hz, hi_hz), K=K, K_se=se[0], B=B, B_se=se[1], M=M, M_se=se[2], curl_cov=curl_cov,
                  param_df=dof, B_df=dof, instrument=use, vaf=vaf, source=src,
                  n_averages=float(n_d),
                  metadata=dict(recording.metadata)), recording)


def _checked(fit: FrfFit, recording: Recording) -> FrfFit:
    """`fit`, after the warnings of an inverted force sign (`ident.checks.warn_if_force_sign_inverted`) and of a
    force that lags the position (`ident.lag`: a phase slope in Z that K, B, M cannot follow)."""
    warn_if_force_sign_inverted(fit.M, fit.M_se, fit.K, recording.metadata, fit.source)
    warn_if_force_lags(recording, method="frf")
    return fit


def _fit_lines(recording: Recording, lines: dict, band: tuple[float, float], use: str) -> FrfFit:
    src = recording.source
    if band[1] > recording.rate / 2:
        raise DesignError(f"invalid value for the 'band' parameter: the band must lie below {recording.rate / 2:g} Hz")
    li = line_impedance(recording, lines, src)
    (K, B, M), (K_se, B_se, M_se), df = fit_lines_kbm(li["own"], band, li["quiet"], src)
    vaf = _vaf(recording, K, B, M, cutoff=min(1.5 * band[1], 0.45 * recording.rate))
    return FrfFit(frequencies_hz=li["frequencies"], impedance=li["impedance"], impedance_var=li["variance"],
                  coherence=li["coherence"], dof=2.0 * NOISE_BINS, band_hz=band, K=K, K_se=K_se, B=B, B_se=B_se, M=M,
                  M_se=M_se, curl_cov=curl_cov_of(np.diag(K_se.reshape(-1) ** 2)), param_df=df, B_df=df,
                  instrument=use, vaf=vaf, source=src, n_averages=float(li["periods"]), spectrum="lines",
                  metadata=dict(recording.metadata) if not lines.get("detected") else {
                      **recording.metadata, "multisine_detected": {
                          "period_s": lines["period"], "start_s": lines["start"],
                          "frequencies_hz": {a: np.asarray(lines[a]).tolist() for a in lines["axes"]}}})


def _vaf(recording: Recording, K, B, M, *, cutoff: float) -> float:
    x, v, a, f = filtered_kinematics(recording.t, recording.position, recording.force, cutoff=cutoff)
    # in place: a 10-minute record's kinematics are 4 x 9 MB, and each temporary as much again
    x -= x.mean(axis=0)
    pred = x @ K.T
    del x
    pred += v @ B.T
    del v
    pred += a @ M.T
    del a
    pred -= pred.mean(axis=0)
    f -= f.mean(axis=0)
    total = float(np.einsum("ij,ij->", f, f))
    f += pred  # the residual: the force minus the model's -K d - B v - M a
    return float(100.0 * (1.0 - float(np.einsum("ij,ij->", f, f)) / total))

"""Two-sided d x d impulse response of the impedance (d = 1, 2 or 3 coordinates), and K, B, M fitted to it.

Model (Kearney & Hunter; REKLAB's ``irf``): F_i(t) = F0_i - sum_k sum_tau h_ik(tau) d_k(t - tau) dt over
lags tau = -L..L, so that Z(jw) = sum_tau h(tau) e^(-jw tau) dt is the impedance (Z = K + jwB - w^2 M for
a linear subject). Position and force pass through one zero-phase low-pass (at 0.4 x `rate`, or lower: below)
and are decimated to `rate` Hz, which leaves the linear model exact.

Solution: least squares on the lagged displacements with a pseudo-inverse of reduced rank: the
singular values of the (centred, scaled) design are taken in decreasing order and the rank r minimises
Rissanen's MDL, n log(RSS_r / n) + r log n, summed over the d force rows (the rows share the design).
Directions of the design that the perturbation does not excite (frequencies above its band) are left
out, which is what keeps the estimate from amplifying noise there.

With the commanded position (`instrument`, by default when the recording has it), the command
instruments the measured displacement, whose encoder noise otherwise biases the least-squares IRF (errors in
variables: K's diagonal 0.4-0.5 SE low over 30 records of 60 s with 20 um) and, twice differentiated by the
mass term, fills the residual with noise far above the perturbation's band. Position, force and command then
pass through the low-pass at the command's band (`ident.kinematics.instrument_band`: 99 % of its acceleration
power), which keeps what the command excites. The instruments are the
principal directions of the lagged command (its SVD, U S V^T), the rank r by MDL on the force's
projections onto them (the command is noise-free, so the directions it does not excite carry noise alone),
at most the directions whose first-stage F, s_k^2 over the variance of what of X the command does not
explain, is `MIN_FIRST_STAGE_F` (on a multisine, whose command's singular values fall to 1e-11, MDL alone
kept directions that made U_r^T X V_r singular), and the IRF is coef = V_r (U_r^T X V_r)^-1 U_r^T y. Its covariance is conditional on the instruments
(`ident.hac.conditional_hac`).

K, B, M with the command: the parametric impedance closest to the IRF where the command has its power, the
least-squares fit of -(K c + B c' + M c'') to the IRF's response to the command, sum_tau h(tau) c(t - tau) dt
(c' and c'' by fourth-order central differences of the filtered command at the recording's rate). Like the
moments it is linear in the IRF, but it weighs each of the IRF's directions by how strongly the command
excites it, so the directions the rank rule drops (which it must: weak instruments) move it little. The
moments weigh every direction alike (a ramp and a parabola over +/- 50 ms have content at every frequency),
and the dropped directions carry the M term's large high-frequency part: on a slow 4th-order Butterworth
spectrum they put Kxx +0.49, Mxx +0.59 and Myy +0.66 SE high over 100 records of 20 s
(`tests/ident/test_irf_spectra.py`; an independent generator); the band fit's means are within +/- 0.20 on
that spectrum, the package's stochastic() and a multisine, RMS 0.87-1.26.

Without the command, the fit is least squares on the measured position, whose encoder noise is in its
regressors. The low-pass comes down to the position's signal band (`ident.kinematics.signal_band`: where its
spectrum is still 10 times the encoder noise's); above it the regressors are noise alone, their directions
attenuated toward zero (on a 12 Hz multisine the IRF's moments put K 3.5-4 SE and M 6.7-7.8 SE low). The
covariance is the sandwich of the rank-r pseudo-inverse with the HAC of its scores U_r[t] e_t conditional on
the design (`ident.hac.conditional_hac`); the prewhitened Bartlett HAC used before gave SEs 1.5-3 times too
large (K's z RMS 0.27-0.35 on the Butterworth spectrum). K, B, M are the same band fit, weighted by the
measured position low-passed at its clean band, where its spectrum is `CLEAN_BAND_SNR` (1e4) times the
noise's: there the least-squares IRF's errors-in-variables attenuation is at most 1e-4 (at 1e3 the
diagonal M's were 0.1-0.3 SE low over 100 records). Over 100 records of 20 s on each of the three spectra:
means within +/- 0.22, RMS 0.87-1.26; at 60 um of encoder noise (20 records of 60 s) within 0.52.

Standard errors are linear maps of the IRF's covariance; bounds on h are +/- t quantiles at its df. K, B, M are
linear in the IRF, so Cov(vec K) is the full d^2 x d^2 one, and the curl's covariance (1 x 1 in the plane,
3 x 3 in space) is its contrasts' (`ident.frequency.kbm.curl_cov_of`). `vaf`: the variance of the
(filtered) force accounted for by the IRF, %.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal, stats

from protocols.errors import DesignError, RecordingError
from protocols.recording import Recording

from ..checks import check_excitation, warn_if_force_sign_inverted
from ..lag import warn_if_force_lags
from ..kinematics import SIGNAL_BAND_SNR, _differences, instrument_band, signal_band
from ..hac import conditional_hac, drift_text, line_basis, partialled
from ..text import units_of
from .kbm import KbmFitMixin, curl_cov_of

__all__ = ["IrfFit", "fit_irf", "mdl_rank", "IRF_INSTRUMENTS"]

IRF_INSTRUMENTS = ("auto", "command", "none")


def mdl_rank(rss: NDArray[np.float64], n: int) -> int:
    """Rank (1-based) minimising n log(RSS_r / n) + r log n, for RSS_r of ranks 1..len(rss)."""
    r = np.arange(1, rss.size + 1)
    return int(r[np.argmin(n * np.log(np.maximum(rss, 1e-300) / n) + r * np.log(n))])


@dataclass(frozen=True, eq=False)
class IrfFit(KbmFitMixin):
    lags_s: NDArray[np.float64]  # (n_lag,)
    h: NDArray[np.float64]  # (n_lag, d, d): h[:, i, k], N/m/s (N m/rad/s for a joint)
    h_se: NDArray[np.float64]
    df: float
    rank: int
    vaf: float
    rate: float
    n_samples: int
    metadata: dict[str, Any] = field(default_factory=dict)
    instrument: str = "none"
    drift_lines_hz: tuple[float, ...] = ()  # spectral lines of the residuals fitted as nuisance (periodic drift)

    method = "irf"

    @property
    def test_df(self) -> float:
        return self.df

    def bounds(self, alpha: float = 0.05) -> tuple[NDArray, NDArray]:
        half = stats.t.ppf(1 - alpha / 2, self.df) * self.h_se
        return self.h - half, self.h + half

    def to_dict(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> dict[str, Any]:
        lo, hi = self.bounds(alpha)
        return {**self._kbm_dict(alpha, min_ratio),
                "cov_type": self._cov_text(),
                "instrument": self.instrument,
                "lags_s": self.lags_s.tolist(), "irf": self.h.tolist(), "irf_lo": lo.tolist(), "irf_hi": hi.tolist(),
                "rank": self.rank, "vaf": self.vaf, "rate_hz": self.rate, "drift_lines_hz": list(self.drift_lines_hz)}

    def minus_calibration(self, empty: "IrfFit") -> "IrfFit":
        """This fit minus an empty-handle calibration's (`ident.robot.subtract_calibration`)."""
        import dataclasses

        from .kbm import curl_df_minus, kbm_minus

        if self.lags_s.shape != empty.lags_s.shape or not np.allclose(self.lags_s, empty.lags_s):
            raise DesignError("the calibration's lags differ from the subject's; use the same --max-lag and "
                              "sampling rate")
        df = curl_df_minus(self, self.df, empty, empty.df)
        return dataclasses.replace(self, h=self.h - empty.h, h_se=np.hypot(self.h_se, empty.h_se), df=df,
                                   metadata={**self.metadata, "calibration": empty.source}, **kbm_minus(self, empty))

    def without_handle_mass(self, mass: float) -> "IrfFit":
        """M without a handle of `mass` kg (from the IRF's second moment; h keeps the handle's m delta'')."""
        import dataclasses

        return dataclasses.replace(self, M=self.M - mass * np.eye(self.n_coordinates),
                                   metadata={**self.metadata, "handle_mass_kg": mass})

    def summary(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
        d = self.n_coordinates
        lines = [self._kbm_head("impulse-response"),
                 f"h ({d} x {d}, ({units_of(self.coordinates)['K']})/s), lags {1e3 * self.lags_s[0]:g} to "
                 f"{1e3 * self.lags_s[-1]:g} ms at {self.rate:g} Hz; pseudo-inverse rank "
                 f"{self.rank} (MDL); instrument: {self.instrument}; VAF {self.vaf:.1f} %; K, B, M "
                 + ("fitted to the IRF's response to the command" if self.instrument == "command" else
                    "fitted to the IRF's response to the position's clean band"),
                 f"covariance: {self._cov_text()}", ""]
        return "\n".join(lines + self._kbm_lines(alpha, min_ratio))

    def _cov_text(self) -> str:
        return ((f"instrumented by the command's principal directions (rank {self.rank} by MDL), HAC "
                 "conditional on them" if self.instrument == "command" else
                 f"pseudo-inverse (rank {self.rank} by MDL), HAC conditional on the design")
                + drift_text(self.drift_lines_hz))


def _pinv_solution(U, s, Vt, proj, Xs, y_c, scale, rank: int):
    """The rank-`rank` pseudo-inverse solution on the scaled design: (coef, covariance of vec(coef) with row
    x's coefficients first, residuals, the HAC), coefficients and covariance back in the design's units.

    Sandwich: coef = A y with A = V_r S^-1 U_r^T; the scores are U_r[t] times each row's residual.
    """
    m, d = y_c.shape
    pinv_rows = Vt[:rank].T / s[:rank]  # (p, r): coef = pinv_rows @ (U_r^T y)
    coef_s = pinv_rows @ proj[:rank]  # (p, d)
    resid = y_c - Xs @ coef_s
    A = np.kron(np.eye(d), pinv_rows)  # (d p, d r) acting on [row x; row y; ...]
    unscale = np.tile(1.0 / scale, d)
    hac = conditional_hac(U[:, :rank], resid)  # the scores U_r[t] e_t, conditional on the design
    cov = (A @ hac.meat @ A.T * m / (m - rank)) * np.outer(unscale, unscale)
    return coef_s / scale[:, None], cov, resid, hac


#: Smallest first-stage F (squared singular value of the command over the first stage's noise variance) of a
#: direction the instrumented IRF keeps (Staiger & Stock's weak-instrument rule of thumb).
MIN_FIRST_STAGE_F = 10.0
#: ... and at least this fraction of the command's largest singular value (a noise-free measured position
#: leaves the first stage without noise, and the numerically null directions would make U_r^T X V_r singular).
MIN_RELATIVE_SV = 1e-6
#: Without the command, K, B, M are weighted by the measured position below the frequency where its spectrum
#: falls to this multiple of the encoder noise's (`ident.kinematics.signal_band`): there the least-squares
#: IRF's errors-in-variables attenuation is at most 1 / CLEAN_BAND_SNR.
CLEAN_BAND_SNR = 1e4


def _iv_solution(Xs, Zs, y_c, scale):
    """The IRF instrumented by the lagged command's principal directions (module docstring): (coef, covariance
    of vec(coef) with row x's coefficients first, residuals, the HAC, rank)."""
    m, d = y_c.shape
    U, sv, Vt = np.linalg.svd(Zs, full_matrices=False)
    proj = U.T @ y_c
    rss = np.sum(y_c**2) - np.cumsum(np.sum(proj**2, axis=1))
    # strong directions only: the command's singular value against the first stage's noise (what of the
    # measured displacement the command does not explain), a first-stage F of at least MIN_FIRST_STAGE_F
    first = Xs - U @ (U.T @ Xs)
    noise = float(np.sqrt(np.mean(first**2)))
    strong = int(np.sum(sv >= max(np.sqrt(MIN_FIRST_STAGE_F) * noise, MIN_RELATIVE_SV * sv[0])))
    rank = min(mdl_rank(rss, d * m), max(strong, 1))
    Ur, Vr = U[:, :rank], Vt[:rank].T
    a_inv = np.linalg.inv(Ur.T @ Xs @ Vr)
    coef_s = Vr @ (a_inv @ proj[:rank])
    resid = y_c - Xs @ coef_s
    hac = conditional_hac(Ur, resid)
    T = np.kron(np.eye(d), Vr @ a_inv)
    unscale = np.tile(1.0 / scale, d)
    cov = (T @ hac.meat @ T.T) * np.outer(unscale, unscale)
    return coef_s / scale[:, None], cov, resid, hac, rank


def _decimated_derivatives(x: NDArray, rate: float, step: int, trim: int) -> tuple[NDArray, NDArray]:
    """x' and x'' of the filtered series x (n, d) by fourth-order central differences at its `rate`, then
    decimated by `step` and trimmed by `trim` samples at each end, as the fit's series are."""
    v, a = _differences([x[2 + k : x.shape[0] - 2 + k] for k in range(-2, 3)], 1.0 / rate)
    return tuple(np.pad(z, ((2, 2), (0, 0)))[::step][trim:-trim] for z in (v, a))


def fit_irf(recording: Recording, *, max_lag: float = 0.05, rate: float = 200.0, instrument: str = "auto") -> IrfFit:
    """Two-sided d x d IRF of the impedance (d = `recording.dof`), lags -`max_lag`..`max_lag` s at `rate` Hz
    (module docstring).

    `instrument`: 'command' (the commanded position instruments the measured one; the default 'auto' when
    the recording has it) or 'none' (least squares on the measured displacement).
    """
    check_excitation(recording)
    src = recording.source
    if instrument not in IRF_INSTRUMENTS:
        raise DesignError(f"invalid value for the 'instrument' parameter: expected one of {', '.join(IRF_INSTRUMENTS)}, "
                          f"but got {instrument!r}")
    if instrument == "command" and recording.commanded is None:
        raise RecordingError(f"{src}: --instrument command needs the commanded position (x_cmd, y_cmd or --schedule)")
    use_iv = recording.commanded is not None and instrument != "none"
    if not (np.isfinite(max_lag) and 0 < max_lag <= 1.0):
        raise DesignError(f"invalid value for the 'max_lag' parameter: expected (0, 1] s, but got {max_lag!r}")
    step = int(round(recording.rate / rate))
    if step < 1:
        raise DesignError(f"invalid value for the 'rate' parameter: expected at most the recording's {recording.rate:g} Hz")
    fs = recording.rate / step
    corner = 0.4 * fs
    channels = [recording.position, recording.force]
    if use_iv:
        corner = min(corner, instrument_band(recording.commanded, recording.rate))
        channels.append(recording.commanded)
    else:  # above the measured position's signal band its regressors are encoder noise alone (module docstring)
        band, clean = signal_band(recording.position, recording.rate, (SIGNAL_BAND_SNR, CLEAN_BAND_SNR))
        corner = min(corner, band)
    sos = signal.butter(4, corner, fs=recording.rate, output="sos")
    full = signal.sosfiltfilt(sos, np.hstack(channels), axis=0)
    nd = recording.position.shape[1]
    both = full[::step]
    trim = int(np.ceil(0.1 * fs))
    if use_iv:
        cv_, ca_ = _decimated_derivatives(full[:, 2 * nd :], recording.rate, step, trim)
    both = both[trim:-trim]
    d, f = both[:, :nd] - both[:, :nd].mean(axis=0), both[:, nd : 2 * nd]
    n_lag = int(round(max_lag * fs))
    lags = np.arange(-n_lag, n_lag + 1)
    m = d.shape[0] - 2 * n_lag
    p = nd * lags.size
    if m < 10 * (p + 1):
        raise RecordingError(f"{src}: {m} samples at {fs:g} Hz are too few for a +/- {1e3 * max_lag:g} ms IRF "
                             f"({p} lags; at least {10 * (p + 1)} samples)")
    # X[t, (k, j)] = d_k(t - lag_j), t over the samples with every lag inside the record
    cols = [d[n_lag - lag : n_lag - lag + m, k] for k in range(nd) for lag in lags]
    X = np.column_stack(cols)
    y = f[n_lag : n_lag + m]
    X = X - X.mean(axis=0)
    y_c = y - y.mean(axis=0)
    scale = np.sqrt(np.mean(X**2, axis=0))
    Xs = X / scale
    Zs = None
    if use_iv:
        c = both[:, 2 * nd : 3 * nd] - both[:, 2 * nd : 3 * nd].mean(axis=0)
        c_lag = np.column_stack([c[n_lag - lag : n_lag - lag + m, k] for k in range(nd) for lag in lags])
        Zs = (c_lag - c_lag.mean(axis=0)) / scale

    def solved(Xs, Zs, y_c):
        if Zs is not None:
            return _iv_solution(Xs, Zs, y_c, scale)
        U, s, Vt = np.linalg.svd(Xs, full_matrices=False)
        proj = U.T @ y_c  # (p, d)
        rss = np.sum(y_c**2) - np.cumsum(np.sum(proj**2, axis=1))
        r = mdl_rank(rss, nd * m)
        return _pinv_solution(U, s, Vt, proj, Xs, y_c, scale, r) + (r,)

    coef, cov, _, hac, r = solved(Xs, Zs, y_c)
    drift_hz: tuple[float, ...] = ()
    if hac.lines:
        # a periodic drift's lines, fitted as nuisance regressors by partialling their cosines and sines out of
        # the design, the instruments and the force (Frisch-Waugh-Lovell), as the dynamic fit does; left in,
        # they made the SEs 43 times those without the drift
        drift_hz = tuple(b * fs / m for b in hac.line_bins)
        # with the constant: the columns are centred, and a line's cosine over a fractional number of cycles is not
        basis = np.column_stack([np.ones(m), line_basis(hac.line_bins, m)])
        coef, cov, _, hac, r = solved(*partialled(basis, Xs, Zs, y_c))
        hac = hac._replace(df=max(hac.df - 2.0 * len(drift_hz) - 1.0, 1.0))  # and the constant
    resid = y_c - Xs @ (coef * scale[:, None])  # the drift, if any, stays in the residuals
    dt = 1.0 / fs
    h = -(coef / dt).T.reshape(nd, nd, lags.size).transpose(2, 0, 1)  # (n_lag, i, k); F_i = -sum h d dt
    h_var = (np.clip(np.diag(cov), 0.0, None) / dt**2).reshape(nd, nd, lags.size).transpose(2, 0, 1)
    tau = lags * dt
    # K, B, M: the parametric impedance closest to the IRF where a weighting series c has its power, the
    # least-squares fit of -(K c + B c' + M c'') to the IRF's response to c (module docstring). c is the
    # command, or without one the measured position low-passed at its clean band
    if not use_iv:
        wfull = signal.sosfiltfilt(signal.butter(4, min(clean, corner), fs=recording.rate, output="sos"), full[:, :nd],
                                   axis=0)
        c = wfull[::step][trim:-trim]
        c = c - c.mean(axis=0)
        c_lag = np.column_stack([c[n_lag - lag : n_lag - lag + m, k] for k in range(nd) for lag in lags])
        cv_, ca_ = _decimated_derivatives(wfull, recording.rate, step, trim)
    D = np.hstack([c[n_lag : n_lag + m], cv_[n_lag : n_lag + m], ca_[n_lag : n_lag + m]])
    weights = -np.linalg.lstsq(D - D.mean(axis=0), c_lag - c_lag.mean(axis=0), rcond=None)[0]  # (3 nd, p)
    est, se = {}, {}
    for j, name in enumerate("KBM"):
        L = np.zeros((nd * nd, nd * p))  # row nd i + k: the (i, k) entry (vec K row-major), from force row i
        for i in range(nd):
            L[nd * i : nd * (i + 1), i * p : (i + 1) * p] = weights[j * nd : (j + 1) * nd]
        cvv = L @ cov @ L.T
        est[name] = (L @ coef.T.reshape(-1)).reshape(nd, nd)
        se[name] = np.sqrt(np.clip(np.diag(cvv), 0.0, None)).reshape(nd, nd)
        if name == "K":
            curl_cov = curl_cov_of(cvv)
    vaf = float(100.0 * (1.0 - np.sum(resid**2) / np.sum(y_c**2)))
    fit = IrfFit(lags_s=tau, h=h, h_se=np.sqrt(h_var), K=est["K"], K_se=se["K"], B=est["B"], B_se=se["B"],
                 M=est["M"], M_se=se["M"], curl_cov=curl_cov, df=hac.df, rank=r, vaf=vaf, rate=fs, source=src,
                 n_samples=m, metadata=dict(recording.metadata), instrument="command" if use_iv else "none",
                 drift_lines_hz=drift_hz)
    warn_if_force_sign_inverted(fit.M, fit.M_se, fit.K, recording.metadata, src)
    warn_if_force_lags(recording, method="irf")
    return fit

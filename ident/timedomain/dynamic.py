"""Dynamic estimator: F(t) = F0 - K d(t) - B d'(t) - M d''(t) on whole time series.

Filtering and differentiation (the choice that keeps the estimate unbiased):
one linear filter, a zero-phase Butterworth low-pass at `cutoff` (2nd order
run forwards and backwards by scipy ``sosfiltfilt``: the magnitude of a 4th
order, -6 dB at the cutoff, no phase), is applied to position and force alike, then velocity
and acceleration are central differences of the filtered position. Because
the model is linear and time-invariant, filtering both sides leaves it exactly
true; differentiating the *filtered* position (rather than fitting a
Savitzky-Golay derivative of the raw one next to a force filtered otherwise)
keeps position, its derivatives and the force on the same frequency response,
so the inertial term cannot leak into K. The derivatives are fourth-order
central differences, exact to (w dt)^4 / 30 (velocity) and (w dt)^4 / 90
(acceleration): 1e-6 at 12 Hz and 1 kHz. Second-order ones (np.gradient twice)
err by (w dt)^2 / 3 in the acceleration, 0.2 % at 12 Hz, and because the
inertial force there is some 30 times the elastic one that error alone biased
K by 0.5 % in our tests. The first and
last 3/cutoff seconds (filter transients) are dropped, and the series is
thinned to about 5 x cutoff samples per second, which loses nothing a
cutoff-limited signal holds. With the command as instrument the corner is at
most the command's band (`instrument_band`): above it the measured
kinematics carry only encoder noise, which the instrumented estimate ignores
but the HAC covariance does not.

Solving: columns (1, dx, dy, vx, vy, ax, ay) are scaled to unit RMS, both force
rows are fitted by least squares on the same design. The residuals are
coloured, so the covariance is HAC (`ident.hac`); `cov_type` says which. With
the command as instrument, the instruments are independent of the force and
encoder noise, and the covariance is the one conditional on them (the
residuals' autocovariances against the instruments' known lagged products,
`conditional_hac`): over 400 seeds of 20 s and 100 s it covers 0.94-0.96
under white, 5 Hz and 1 Hz coloured force noise, with and without encoder
noise, where the prewhitened HAC of the scores covered K and M 0.97-0.99.
Without it the measured kinematics carry the encoder noise that is also in
the residuals, and the conditional form alone fails (at a 60 Hz corner, SD of
the standardised Kxx errors 1.5); then the encoder noise's fourth-moment term
and the uncertainty of its estimated level are added (`_eiv_meat`). Variants: ``constrained`` (Ks, Bs and M positive semi-definite, M
symmetric; cvxpy + Clarabel on the Cholesky-reduced problem, so the data size
does not matter) and ``robust`` (Huber loss, scipy ``least_squares``, scale
from the MAD of the least-squares residuals).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize, stats

from protocols.errors import ConditioningWarning, DataWarning, DesignError, RecordingError
from protocols.recording import AXES, Recording

from ..lag import shift_force, warn_if_force_lags
from ..checks import check_excitation, warn_if_force_sign_inverted
from ..hac import LINE_CHECK_DF, _bartlett_moving, conditional_hac, drift_text, line_basis, partialled, spectral_lines
from ..kinematics import (MAX_NOISE_SHARE, encoder_noise_sd, encoder_noise_var_se, filtered_kinematics,
                          filtered_noise_gain, instrument_band)
from ..inference import curl_covariance, curl_test, fit_json
from ..stiffness import Stiffness

__all__ = ["DynamicFit", "fit_dynamic", "DYNAMIC_VARIANTS", "MIN_SAMPLES"]

DYNAMIC_VARIANTS = ("unconstrained", "constrained", "robust")
_NAMES = ("F0", "K", "B", "M")
#: Condition number (scaled design) above which the fit warns, and above which it refuses.
COND_WARN, COND_RANK = 1e4, 1e8
#: Fewest regression samples (after trimming and thinning): 25 per parameter, so the HAC covariance
#: (and its t reference) has room; 100 samples gave 80 % coverage of nominal 95 % intervals.
MIN_SAMPLES = 350
def _axis_blocks(gain: NDArray[np.float64], variances) -> NDArray[np.float64]:
    """(1 + 3d) x (1 + 3d) over the design's columns (1, d, v, a; 7 in the plane: 1, dx, dy, vx, vy, ax, ay):
    each axis's (x, v, a) block the 3 x 3 `gain` times that axis's variance, zero across axes and for the
    intercept."""
    d = len(variances)
    out = np.zeros((1 + 3 * d, 1 + 3 * d))
    for axis in range(d):
        pos = [1 + axis, 1 + d + axis, 1 + 2 * d + axis]
        out[np.ix_(pos, pos)] = variances[axis] * gain
    return out


def _eiv_meat(theta_s, noise_sd, scale, n, rate, cutoff, step, lags):
    """The scores' covariance that the encoder noise adds beyond `conditional_hac`'s (Isserlis, Gaussian noise).

    With measured kinematics x_t = x*_t + n_t the residual e_t = eps_t - n_t^T theta shares n with the
    regressors, and Cov(g_t,r, g_s,r') holds, beyond Gamma_e (x) x x^T, the term S(t - s) theta_r' theta_r^T S(t - s),
    S(l) = E[n_t n_(t-l)^T] (the filtered noise's lagged covariance in the scaled design); summed over t and s.
    """
    gains = filtered_noise_gain(rate, cutoff, lags=np.arange(lags + 1) * step)  # (L + 1, 3, 3)
    p, d = theta_s.shape
    out = np.zeros((p * d, p * d))
    for lag, g in enumerate(gains):
        s_l = _axis_blocks(g, noise_sd**2) / np.outer(scale, scale)
        for s_mat in ([s_l] if lag == 0 else [s_l, s_l.T]):
            left = s_mat @ theta_s  # (p, d): S theta_r
            right = theta_s.T @ s_mat  # (d, p): theta_r^T S
            for r in range(d):
                for r2 in range(d):
                    out[p * r : p * r + p, p * r2 : p * r2 + p] += n * np.outer(left[:, r2], right[r])
    return out


@dataclass(frozen=True, eq=False)
class DynamicFit:
    """Result of the dynamic fit.

    Attributes
    ----------
    params : ndarray (1 + 3d, d)
        Coefficients of (1, d, v, a) for each force component (columns); in the plane
        (1, dx, dy, vx, vy, ax, ay) for Fx and Fy.
    cov : ndarray (d (1 + 3d), d (1 + 3d))
        Covariance of vec(params) (Fx's coefficients, then Fy's, ...), HAC.
    residuals : ndarray (n, d)
        Force residuals on the thinned series, N.
    variant, cov_type : str
    cutoff, delay : float
        Filter corner (Hz) and the force-position delay used (s).
    n_samples : int
        Samples in the regression (after trimming and thinning).
    drift_lines_hz : tuple of float
        Frequencies of the spectral lines found in the residuals (a periodic force drift), fitted as
        nuisance cosines and sines; empty when there were none.
    """

    params: NDArray[np.float64]
    cov: NDArray[np.float64]
    residuals: NDArray[np.float64]
    variant: str
    cov_type: str
    cutoff: float
    delay: float
    n_samples: int
    condition_number: float
    source: str
    metadata: dict[str, Any] = field(default_factory=dict)
    n_epochs: int = 0
    df: float = float("inf")  # degrees of freedom of the t tests and intervals
    instrument: str = "none"  # 'command' (IV) or 'none'
    encoder_noise_m: tuple[float, ...] | None = None  # estimated and corrected for (instrument 'none')
    drift_lines_hz: tuple[float, ...] = ()  # spectral lines of the residuals fitted as nuisance (periodic drift)

    method = "dynamic"

    @property
    def dof(self) -> int:
        return int(self.params.shape[1])

    def _rows(self, block: int) -> slice:
        d = self.dof
        return slice(1 + block * d, 1 + (block + 1) * d)

    def _matrix(self, rows: slice) -> NDArray[np.float64]:
        return -self.params[rows].T  # row i of K is minus the coefficients of F_i

    @property
    def K(self) -> NDArray[np.float64]:
        return self._matrix(self._rows(0))

    @property
    def B(self) -> NDArray[np.float64]:
        return self._matrix(self._rows(1))

    @property
    def M(self) -> NDArray[np.float64]:
        return self._matrix(self._rows(2))

    @property
    def F0(self) -> NDArray[np.float64]:
        return self.params[0].copy()

    def _se(self, rows: slice) -> NDArray[np.float64]:
        se = np.sqrt(np.clip(np.diag(self.cov), 0, None)).reshape(self.params.shape[::-1])  # [equation, coefficient]
        return se[:, rows]

    @property
    def K_se(self):
        return self._se(self._rows(0))

    @property
    def B_se(self):
        return self._se(self._rows(1))

    @property
    def M_se(self):
        return self._se(self._rows(2))

    @cached_property
    def stiffness(self) -> Stiffness:
        return Stiffness(self.K)

    @cached_property
    def curl_cov(self) -> NDArray[np.float64] | None:
        """Covariance of the curl's components (1 x 1 in the plane, 3 x 3 in space; None for one coordinate)."""
        return curl_covariance(self.cov, self.params.shape[0], self.dof)

    @cached_property
    def curl_se(self):
        """The curl's HAC standard error (a number in the plane, one per component in space, None for d = 1)."""
        if self.curl_cov is None:
            return None
        se = np.sqrt(np.clip(np.diag(self.curl_cov), 0.0, None))
        return float(se[0]) if self.dof == 2 else se

    def curl_test(self, alpha: float = 0.05):
        """Test of curl = 0 with the HAC covariance and `df`: in the plane the two-sided t-test and its
        (1 - alpha) CI; in space the joint F(3, df) test of Ka = 0 and a t interval per component (3, 2);
        for one coordinate (None, None)."""
        return curl_test(self.stiffness.curl, self.curl_cov, self.df, alpha)

    def conf_int(self, alpha: float = 0.05) -> dict[str, NDArray[np.float64]]:
        """t (1 - alpha) intervals of K, B, M ({'K': (d, d, 2), ...}, [..., 0] lower, [..., 1] upper), df `df`."""
        z = stats.t.ppf(1 - alpha / 2, self.df)
        out = {}
        for name in ("K", "B", "M"):
            est, se = getattr(self, name), getattr(self, f"{name}_se")
            out[name] = np.stack([est - z * se, est + z * se], axis=-1)
        return out

    def minus_calibration(self, empty: "DynamicFit") -> "DynamicFit":
        """This fit minus an empty-handle calibration's (`ident.robot.subtract_calibration`)."""
        import dataclasses

        from ..inference import satterthwaite_sum_df

        if self.dof == 1:  # no curl: the df of the stiffness itself
            df = float(satterthwaite_sum_df(self.K_se[0, 0] ** 2, self.df, empty.K_se[0, 0] ** 2, empty.df))
        else:
            df = float(np.min(satterthwaite_sum_df(np.square(self.curl_se), self.df, np.square(empty.curl_se),
                                                   empty.df)))
        return dataclasses.replace(self, params=self.params - empty.params, cov=self.cov + empty.cov, df=df,
                                   metadata={**self.metadata, "calibration": empty.source})

    def without_handle_mass(self, mass: float) -> "DynamicFit":
        """This fit with a handle of `mass` kg removed from M (`ident.robot.remove_handle_mass`)."""
        import dataclasses

        params = self.params.copy()
        params[self._rows(2)] += mass * np.eye(self.dof)  # the acceleration rows: their coefficients are -M^T
        return dataclasses.replace(self, params=params, metadata={**self.metadata, "handle_mass_kg": mass})

    def to_frame(self, *, alpha: float = 0.05, min_ratio: float = 0.05):
        """One-row pandas DataFrame for batch tables."""
        from ..frames import fit_row

        return fit_row(self, alpha=alpha, min_ratio=min_ratio)

    def to_dict(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> dict[str, Any]:
        p, ci = self.curl_test(alpha)
        out = fit_json(method=self.method, n_epochs=self.n_epochs, stiffness=self.stiffness, K_se=self.K_se,
                       curl_se=self.curl_se, curl_p=p, curl_ci=ci, alpha=alpha, min_ratio=min_ratio,
                       source=self.source, B=self.B, M=self.M,
                       coordinates=self.metadata.get("coordinates", "endpoint"))
        return {
            **out,
            "B_se": self.B_se.tolist(), "M_se": self.M_se.tolist(), "cov_type": self.cov_type,
            **({"curl_df": self.df} if self.dof > 1 else {"df": self.df}), "instrument": self.instrument,
            "encoder_noise_m": None if self.encoder_noise_m is None else list(self.encoder_noise_m),
            "drift_lines_hz": list(self.drift_lines_hz),
            "variant": self.variant, "cutoff_hz": self.cutoff, "delay_s": self.delay, "n_samples": self.n_samples,
        }

    def summary(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
        from .summary import dynamic_summary

        return dynamic_summary(self, alpha=alpha, min_ratio=min_ratio)


def _scaled_design(x, v, a):
    cols = np.column_stack([np.ones(x.shape[0]), x - x.mean(axis=0), v, a])
    scale = np.sqrt(np.mean(cols**2, axis=0))
    scale[0] = 1.0
    return cols, scale


def _labels(d: int) -> list[str]:
    """The design's regressors after the intercept: ('x displacement', 'y displacement', 'x velocity', ...)."""
    axes = ("",) if d == 1 else AXES[:d]
    return [f"{a} {kind}".strip() for kind in ("displacement", "velocity", "acceleration") for a in axes]


def _entry_names(d: int) -> list[str]:
    """'Kxx', 'Kxy', ... 'Mzz' in the order of the coefficients (row r: force component, j: regressor)."""
    axes = ("",) if d == 1 else AXES[:d]
    return [f"{'KBM'[j // d]}{axes[r] if d > 1 else ''}{axes[j % d]}" for r in range(d) for j in range(3 * d)]


def fit_dynamic(recording: Recording, *, variant: str = "unconstrained", cutoff: float = 30.0, delay: float = 0.0,
                hac_lags: int | None = None, phases: tuple[str, ...] | None = None,
                symmetric_mass: bool = True, instrument: str = "auto") -> DynamicFit:
    """Fit K, B and M from the whole time series of a recording.

    Parameters
    ----------
    recording : Recording
    variant : {'unconstrained', 'constrained', 'robust'}
    cutoff : float
        Low-pass corner applied to position and force alike, Hz (default 30). With the command
        as instrument, at most the command's band (`instrument_band`); the JSON's `cutoff_hz`
        is the corner used.
    delay : float
        Force lags position by this much, s (default 0; negative: it leads); rounded to samples. A lag left in
        the data is warned of with its estimate (`ident.lag`).
    hac_lags : int, optional
        Fixed Newey-West lags on the scores instead of the automatic covariance (module docstring).
    phases : tuple of str, optional
        Keep only samples in these phases (e.g. ``("hold",)``); default all.
    symmetric_mass : bool
        constrained variant: also require M symmetric (default True; a mass
        matrix is). Without it the constraints are the three PSD ones only, and
        an unconstrained estimate that meets them is returned unchanged.
    instrument : {'auto', 'command', 'none'}
        'command': the commanded displacement (its filtered derivatives are free of
        encoder noise) instruments the measured one (IV); 'none': least squares on the
        measured position, corrected for the encoder noise's errors-in-variables bias;
        'auto' (default): 'command' when the recording has one (unconstrained variant).

    Raises
    ------
    DesignError
        If the perturbation does not excite some regressor (for example no y
        motion), naming what is missing; warns when it is only weak. Also when the
        force or the position carries no response, or the encoder noise dominates
        the acceleration at this cutoff.
    RecordingError
        Too few samples (fewer than `MIN_SAMPLES` after trimming and thinning).
    """
    if variant not in DYNAMIC_VARIANTS:
        raise DesignError(f"invalid value for the 'variant' parameter: expected one of {', '.join(DYNAMIC_VARIANTS)}, but got {variant!r}")
    if instrument not in ("auto", "command", "none"):
        raise DesignError(f"invalid value for the 'instrument' parameter: expected auto, command or none, but got {instrument!r}")
    if not (isinstance(delay, (int, float)) and np.isfinite(delay)):
        raise DesignError(f"invalid value for the 'delay' parameter: expected a finite number of seconds, but got {delay!r}")
    if instrument == "command" and recording.commanded is None:
        raise DesignError(f"{recording.source}: --instrument command needs the commanded position "
                          "(x_cmd, y_cmd columns, or --schedule)")
    if instrument == "command" and variant != "unconstrained":
        raise DesignError(f"{recording.source}: the command instrument applies to the unconstrained variant only")
    use_iv = variant == "unconstrained" and recording.commanded is not None and instrument != "none"
    check_excitation(recording)
    t = recording.t
    rate = (t.size - 1) / float(t[-1] - t[0])
    lag = int(round(delay * rate))
    if abs(lag) >= t.size // 2:
        raise DesignError(f"invalid value for the 'delay' parameter: expected |delay| < half the recording, but got {delay!r}")
    shifted = shift_force(recording, delay)  # the force at t + lag answers the position at t (negative: it leads)
    t, x, f, cmd = shifted.t, shifted.position, shifted.force, shifted.commanded
    if not 0 < cutoff < rate / 2:
        raise DesignError(f"invalid value for the 'cutoff' parameter: expected in (0, {rate / 2:g}) Hz, but got {cutoff!r}")
    if use_iv:
        cutoff = min(cutoff, instrument_band(cmd, rate))
    trim = max(2, int(np.ceil(3.0 / cutoff * rate)))
    keep = np.zeros(t.size, dtype=bool)
    keep[trim : t.size - trim] = True
    if phases is not None and recording.phase is not None:
        keep &= np.isin(shifted.phase, phases)
    step = max(1, int(rate // (5.0 * cutoff)))
    idx = np.flatnonzero(keep)[::step]
    if idx.size < MIN_SAMPLES:
        need = MIN_SAMPLES * step / rate + 2 * trim / rate
        raise RecordingError(f"{recording.source}: {idx.size} usable samples after trimming the filter edges and "
                             f"thinning to {rate / step:g} Hz; the dynamic fit needs at least {MIN_SAMPLES} "
                             f"(about {need:.1f} s at a {cutoff:g} Hz cutoff)")
    xf, v, a, y = filtered_kinematics(t, x, f, cutoff=cutoff, at=idx)
    force = y  # y loses a drift's lines below; the residuals keep them
    drift_hz: tuple[float, ...] = ()
    cols, scale = _scaled_design(xf, v, a)
    raw_gram = cols.T @ cols / cols.shape[0]  # second moments; row 0 holds the means
    d = x.shape[1]
    labels = _labels(d)
    every_axis = {1: "perturb", 2: "perturb in x and y", 3: "perturb in x, y and z"}[d]
    rms = np.sqrt(np.clip(np.diag(raw_gram)[1:] - raw_gram[0, 1:] ** 2, 0.0, None))
    kind_scale = np.repeat(rms.reshape(3, d).max(axis=1), d)  # largest RMS of displacement, velocity, acceleration
    weak = [lab for lab, r, big in zip(labels, rms, kind_scale) if not r > 1e-6 * big]
    if weak:
        raise DesignError(f"{recording.source}: the perturbation does not identify K, B and M "
                          f"(missing: {', '.join(weak)}); {every_axis} with a broadband signal")
    xs = cols / scale
    gram = raw_gram / np.outer(scale, scale) * cols.shape[0]  # = xs^T xs
    ev = np.linalg.eigvalsh(gram)
    cond = float(np.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else float("inf")
    if cond > COND_RANK:
        raise DesignError(f"{recording.source}: the perturbation does not identify K, B and M "
                          f"(condition number {cond:.3g}; missing: two regressors move together); "
                          f"{every_axis} with a broadband signal")
    if cond > COND_WARN:
        warnings.warn(f"{recording.source}: the dynamic design is ill-conditioned (condition number {cond:.3g})",
                      ConditioningWarning, stacklevel=2)
    noise_sd = None
    correction = np.zeros_like(gram)  # T * Sigma_nn in the scaled design (errors in variables)
    if use_iv:
        zf, zv, za, _ = filtered_kinematics(t, cmd, None, cutoff=cutoff, at=idx)
        zs = np.column_stack([np.ones(idx.size), zf - zf.mean(axis=0), zv, za]) / scale
        cross = zs.T @ xs
        theta_s = np.linalg.solve(cross, zs.T @ y)
        inst = zs
    else:
        noise_sd = encoder_noise_sd(x)
        gain = filtered_noise_gain(rate, cutoff)
        correction = _axis_blocks(gain, noise_sd**2) / np.outer(scale, scale) * idx.size
        share = np.diag(correction)[1:] / np.diag(gram)[1:]
        if share.max() > MAX_NOISE_SHARE:
            worst = labels[int(np.argmax(share))]
            raise DesignError(f"{recording.source}: encoder noise ({1e6 * noise_sd.max():.3g} um) makes up "
                              f"{100 * share.max():.0f} % of the filtered {worst} at a {cutoff:g} Hz cutoff; "
                              "lower --cutoff or log the commanded position (x_cmd, ...) as an instrument")
        cross = gram - correction
        theta_s = np.linalg.solve(cross, xs.T @ y)
        inst = xs
    resid_s = y - xs @ theta_s
    inv_cross = np.linalg.inv(cross)
    n_par = cols.shape[1] * d
    bread = np.kron(np.eye(d), inv_cross)
    if hac_lags is not None:
        scores = (resid_s.T[:, None, :] * inst.T[None, :, :]).reshape(n_par, idx.size).T
        if not use_iv:
            scores = scores + (correction @ theta_s).T.reshape(n_par) / idx.size  # the corrected moment condition
        lags = int(hac_lags)
        cov_s = bread @ _bartlett_moving(np.ascontiguousarray(scores.T), lags + 1) @ bread.T
        df = float("inf")
        cov_type = f"HAC (Newey-West, Bartlett kernel, {lags} lags at {rate / step:g} Hz, normal reference)"
    else:
        # conditional on the instruments (the command is independent of the force and encoder noise) or,
        # without it, on the measured kinematics, which share the encoder noise with the residuals: then its
        # fourth-moment term and the estimated noise level's uncertainty are added
        hac = conditional_hac(inst, resid_s)
        # a periodic drift left lines in the residuals: they are fitted as nuisance regressors (in the
        # instruments too), by partialling their cosines and sines out of every column (Frisch-Waugh-Lovell:
        # the same K, B, M and sandwich as the longer regression). Left in, a line's error is bounded and
        # the intervals over-covered (0.97-0.98, docs/validation.md). A sinusoid is one in the samples' index
        # only if they are evenly spaced; samples kept from some phases (`phases`) are searched and fitted at
        # their own places, on the grid of the thinned rate (`spectral_lines`)
        uneven = bool(np.any(np.diff(idx) != step))
        bins, grid, positions = (() if uneven else hac.line_bins), idx.size, None
        if uneven and hac.df < LINE_CHECK_DF * idx.size:
            positions = (idx - idx[0]) / step
            grid = int(np.round(positions[-1])) + 1
            bins = spectral_lines(resid_s, positions)[1]
        if bins:
            drift_hz = tuple(b * rate / step / grid for b in bins)
            nb = line_basis(bins, grid, positions)
            xs, y, inst = partialled(nb, xs, y, inst if use_iv else None)
            inst = inst if use_iv else xs
            gram = xs.T @ xs
            cross = inst.T @ xs if use_iv else gram - correction
            theta_s = np.linalg.solve(cross, inst.T @ y)
            resid_s = y - xs @ theta_s
            inv_cross = np.linalg.inv(cross)
            bread = np.kron(np.eye(d), inv_cross)
            hac = conditional_hac(inst, resid_s)  # its lines, if any, are those left: out of the df only
            hac = hac._replace(df=max(hac.df - 2.0 * len(drift_hz), 1.0))
        df = hac.df
        if use_iv:
            cov_s = bread @ hac.meat @ bread.T
            kind = "conditional on the instruments"
        else:
            meat = hac.meat + _eiv_meat(theta_s, noise_sd, scale, idx.size, rate, cutoff, step, int(hac.bandwidth))
            cov_s = bread @ meat @ bread.T
            var_se = encoder_noise_var_se(x)
            for axis in range(d):  # d theta / d sigma_a^2 = (X^T X - C)^-1 C_a theta, C_a = dC / d sigma_a^2
                if noise_sd[axis] > 0:
                    c_a = _axis_blocks(gain, np.eye(d)[axis]) / np.outer(scale, scale) * idx.size
                    d_theta = (inv_cross @ c_a @ theta_s).T.reshape(n_par)
                    cov_s = cov_s + var_se[axis] ** 2 * np.outer(d_theta, d_theta)
            kind = "conditional on the regressors, with the encoder noise's own term"
        cov_type = (f"HAC ({kind}: flat-truncated kernel, residual autocovariances to {hac.bandwidth:.0f} lags "
                    f"at {rate / step:g} Hz; t with {df:.0f} df"
                    + drift_text(drift_hz)
                    + (f"; the df that of the residuals less {hac.lines} spectral line(s)" if hac.lines else "") + ")")
    if use_iv:
        cov_type += "; instrument: commanded displacement"
    elif noise_sd is not None and noise_sd.max() > 0:
        cov_type += f"; errors-in-variables corrected for {1e6 * noise_sd.max():.3g} um encoder noise"
        naive = np.linalg.solve(gram, xs.T @ y)
        se = np.sqrt(np.clip(np.diag(cov_s), 0, None)).reshape(d, cols.shape[1]).T
        bias_se = np.abs(naive - theta_s)[1:] / np.maximum(se[1:], 1e-300)
        if bias_se.max() > 1.0:
            names = _entry_names(d)
            worst = int(np.argmax(bias_se.T.reshape(-1)))  # bias_se[regressor, force row]
            warnings.warn(f"{recording.source}: encoder noise ({1e6 * noise_sd.max():.3g} um) would bias "
                          f"{names[worst]} by {bias_se.max():.1f} SE at a {cutoff:g} Hz cutoff; the estimate is "
                          "corrected for it, which rests on the noise being white; log the commanded position "
                          "(x_cmd, ...) or lower --cutoff", DataWarning, stacklevel=2)
    if variant == "constrained":
        theta_s = _constrained(gram - correction, xs.T @ y, scale, symmetric_mass)
        cov_type += "; constrained estimate, unconstrained covariance"
    elif variant == "robust":
        theta_s = _robust(xs, y, theta_s)
        cov_type += "; Huber estimate, least-squares covariance"
    theta = theta_s / scale[:, None]
    unscale = np.kron(np.eye(d), np.diag(1.0 / scale))
    cov = unscale @ cov_s @ unscale
    # the intercept was fitted at the mean position; report F0 there (the model's d is x - mean x)
    resid = force - cols @ theta
    n_epochs = len(recording.epochs) if recording.phase is not None else 0
    fit = DynamicFit(params=theta, cov=cov, residuals=resid, variant=variant, cov_type=cov_type, cutoff=float(cutoff),
                      delay=lag / rate, n_samples=int(idx.size), condition_number=cond, source=recording.source,
                      metadata=dict(recording.metadata), n_epochs=n_epochs, df=df,
                      instrument="command" if use_iv else "none",
                      encoder_noise_m=None if noise_sd is None else tuple(float(v) for v in noise_sd),
                      drift_lines_hz=drift_hz)
    warn_if_force_sign_inverted(fit.M, fit.M_se, fit.K, recording.metadata, recording.source)
    warn_if_force_lags(recording, cutoff=cutoff, method="dynamic", delay=lag / rate)
    return fit


def _constrained(gram, xty, scale, symmetric_mass):
    """Least squares with Ks, Bs, Ms >= 0 (PSD), M symmetric if asked, via cvxpy + Clarabel (Cholesky-reduced)."""
    import cvxpy as cp

    chol = np.linalg.cholesky(gram)
    z = np.linalg.solve(chol, xty)  # ||X T - Y||^2 = ||L^T T - z||^2 + const
    d = xty.shape[1]
    f0 = cp.Variable(d)
    K, B = cp.Variable((d, d)), cp.Variable((d, d))
    M = cp.Variable((d, d), symmetric=symmetric_mass and d > 1)
    # coefficients of the scaled design: column i of theta is (F0_i, -K_i., -B_i., -M_i.) times the column scales
    theta = cp.vstack([f0[None, :], -K.T, -B.T, -M.T])
    theta_s = cp.multiply(np.repeat(scale[:, None], d, axis=1), theta)
    constraints = [(K + K.T) / 2 >> 0, (B + B.T) / 2 >> 0, ((M + M.T) / 2 if not symmetric_mass else M) >> 0]
    prob = cp.Problem(cp.Minimize(cp.sum_squares(chol.T @ theta_s - z)), constraints)
    prob.solve(solver=cp.CLARABEL)
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise DesignError(f"the constrained dynamic fit did not solve (status {prob.status})")
    return np.asarray(theta_s.value)


def _robust(xs, y, start):
    """Huber-loss fit of each force row (scipy least_squares), scale from the MAD of the LS residuals."""
    out = np.empty_like(start)
    for j in range(y.shape[1]):
        r0 = y[:, j] - xs @ start[:, j]
        scale = 1.4826 * np.median(np.abs(r0 - np.median(r0))) or 1.0
        res = optimize.least_squares(lambda th: (xs @ th - y[:, j]) / scale, start[:, j], jac=lambda th: xs / scale,
                                     loss="huber", f_scale=1.345, method="trf", x_scale="jac")
        out[:, j] = res.x
    return out

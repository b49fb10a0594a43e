"""Time-varying stiffness K(t) (and B(t)) during movement or changing co-contraction.

Two estimators:

- `fit_ensemble`: ensemble regression across repeated trials aligned on the
  perturbation onset (epoch 0's onset). At each instant the deviations of the
  trials' forces from their ensemble mean are regressed on the deviations of
  displacement, velocity and acceleration: F_r(t) - <F>(t) =
  -K(t) (x_r - <x>) - B(t) (v_r - <v>) - M(t) (a_r - <a>), across trials r. It
  needs more trials than the 6 regressors of each force row; its bands take
  t quantiles with R - 7 degrees of freedom (R trials).
- `fit_kalman`: one recording, parameters theta = (F0, K, B, M) as a random
  walk, observed through F(t) = F0 - K d - B d' - M d'' (filterpy's
  KalmanFilter, then its RTS smoother). Position and force are filtered and
  differentiated as in `ident.dynamic`, then thinned to `rate` Hz. The
  process noise is q^2 dt times the square of each block's scale from a
  time-invariant fit (K, B and F0 drift; M is held constant); q (fractional
  change per sqrt(s)) is chosen by maximum likelihood over a grid unless
  given. The measurement noise is the residual variance of the time-invariant
  fit. Bands are +/- 1.96 smoothed standard deviations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from protocols.errors import DesignError, RecordingError
from protocols.recording import Recording

from .checks import check_excitation
from .dynamic import filtered_kinematics, fit_dynamic
from .stiffness import Stiffness

__all__ = ["TimeVaryingFit", "fit_ensemble", "fit_kalman", "PROCESS_NOISE_GRID"]

#: Grid of q (fractional parameter change per sqrt(s)) searched by maximum likelihood.
PROCESS_NOISE_GRID = (0.003, 0.01, 0.03, 0.1, 0.3, 1.0)
_Z95 = 1.959963984540054


@dataclass(frozen=True, eq=False)
class TimeVaryingFit:
    """K(t) (and B(t)) with standard errors; arrays of shape (m, 2, 2) at times `t` (s)."""

    t: NDArray[np.float64]
    K_t: NDArray[np.float64]
    K_t_se: NDArray[np.float64]
    B_t: NDArray[np.float64]
    B_t_se: NDArray[np.float64]
    tv_method: str
    source: str
    process_noise: float | None = None
    log_likelihoods: dict[float, float] = field(default_factory=dict)
    n_epochs: int = 0
    metadata: dict[str, Any] = field(default_factory=dict)
    df: float | None = None  # t degrees of freedom of the bands (ensemble: trials - 7); None: normal

    method = "timevarying"

    @property
    def K(self) -> NDArray[np.float64]:
        """Time average of K(t), N/m."""
        return self.K_t.mean(axis=0)

    @property
    def stiffness(self) -> Stiffness:
        return Stiffness(self.K)

    def bands(self, alpha: float = 0.05) -> tuple[NDArray, NDArray]:
        """Pointwise (1 - alpha) bands of K(t): (lower, upper), each (m, 2, 2); t(`df`) quantiles, else normal."""
        from scipy import stats

        z = stats.norm.ppf(1 - alpha / 2) if self.df is None else stats.t.ppf(1 - alpha / 2, self.df)
        return self.K_t - z * self.K_t_se, self.K_t + z * self.K_t_se

    def conf_int(self, alpha: float = 0.05) -> NDArray[np.float64]:
        lo, hi = self.bands(alpha)
        return np.stack([lo, hi], axis=-1)

    def to_dict(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> dict[str, Any]:
        from .inference import fit_json

        lo, hi = self.bands(alpha)
        out = fit_json(method=self.method, n_epochs=self.n_epochs, stiffness=self.stiffness,
                       K_se=np.sqrt(np.mean(self.K_t_se**2, axis=0)), curl_se=None, curl_p=None, curl_ci=None,
                       alpha=alpha, min_ratio=min_ratio, source=self.source, B=self.B_t.mean(axis=0))
        return {
            **out,
            "tv_method": self.tv_method, "process_noise": self.process_noise, "band_df": self.df,
            "t": self.t.tolist(), "K_t": self.K_t.reshape(-1, 4).tolist(),
            "K_t_lo": lo.reshape(-1, 4).tolist(), "K_t_hi": hi.reshape(-1, 4).tolist(),
        }

    def to_frame(self, *, alpha: float = 0.05, min_ratio: float = 0.05):
        """One row per instant: t, K entries and their bands."""
        import pandas as pd

        lo, hi = self.bands(alpha)
        data = {"t": self.t}
        for name, i, j in (("xx", 0, 0), ("xy", 0, 1), ("yx", 1, 0), ("yy", 1, 1)):
            data[f"K{name}"], data[f"K{name}_lo"], data[f"K{name}_hi"] = self.K_t[:, i, j], lo[:, i, j], hi[:, i, j]
        return pd.DataFrame(data)

    def summary(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
        lo, hi = self.bands(alpha)
        lines = [f"springlike time-varying fit ({self.tv_method}): {self.source}",
                 f"{self.t.size} instants from {self.t[0]:.2f} to {self.t[-1]:.2f} s"
                 + (f"; process noise q = {self.process_noise:g} /sqrt(s)" if self.process_noise else ""),
                 "", "    t (s)        Kxx            Kxy            Kyx            Kyy   (N/m, 95% band)"]
        for k in np.linspace(0, self.t.size - 1, min(9, self.t.size)).astype(int):
            cells = [f"{self.K_t[k, i, j]:7.1f} +/-{(hi[k, i, j] - lo[k, i, j]) / 2:5.1f}" for i in range(2) for j in range(2)]
            lines.append(f"  {self.t[k]:7.2f}  " + "  ".join(cells))
        return "\n".join(lines)


def fit_ensemble(recordings: Recording | Sequence[Recording], *, cutoff: float = 30.0, before: float = 0.2,
                 after: float | None = None) -> TimeVaryingFit:
    """Ensemble regression across repeated trials aligned on perturbation onset.

    Parameters
    ----------
    recordings : Recording or sequence of Recording
        Repeated trials (at least 8), each aligned on its first epoch's onset;
        or one recording whose epochs are the trials.
    cutoff : float
        Low-pass on position and force, Hz.
    before, after : float
        Window around each onset, s (`after` default: as long as every trial allows).
    """
    recs = [recordings] if isinstance(recordings, Recording) else list(recordings)
    for r in recs:
        check_excitation(r)
    segs = []  # (onset index, end index, filtered arrays) per trial
    for r in recs:
        if r.phase is None or not r.epochs:
            raise RecordingError(f"{r.source}: no epochs; trials are aligned on the epochs' onsets")
        arrays = filtered_kinematics(r.t, r.position, r.force, cutoff=cutoff)
        onsets = [int(np.searchsorted(r.t, e.onset)) for e in r.epochs]
        if len(recs) > 1:
            onsets = onsets[:1]
        ends = onsets[1:] + [r.t.size]
        segs += [(i0, i1, arrays) for i0, i1 in zip(onsets, ends)]
    if len(segs) < 8:
        raise DesignError(f"ensemble regression needs at least 8 repeated trials (6 regressors per force row), got {len(segs)}")
    rate = recs[0].rate
    if any(abs(r.rate - rate) > 1e-6 * rate for r in recs):
        raise RecordingError("ensemble regression needs trials at one sampling rate")
    n_before = int(round(before * rate))
    room = min(i1 - i0 for i0, i1, _ in segs)
    n_after = room if after is None else min(room, int(round(after * rate)))
    if any(i0 - n_before < 0 for i0, _, _ in segs) or n_after < 2:
        raise RecordingError("trials are too short for the requested window around the onset")
    sl = [slice(i0 - n_before, i0 + n_after) for i0, _, _ in segs]
    X = np.stack([np.concatenate([a[0][w], a[1][w], a[2][w]], axis=1) for (_, _, a), w in zip(segs, sl)])  # (R, m, 6)
    F = np.stack([a[3][w] for (_, _, a), w in zip(segs, sl)])  # (R, m, 2)
    Xc, Fc = X - X.mean(axis=0), F - F.mean(axis=0)
    rcount = Xc.shape[0]
    gram = np.einsum("rmi,rmj->mij", Xc, Xc)
    theta = np.linalg.solve(gram, np.einsum("rmi,rmk->mik", Xc, Fc))  # (m, 6, 2)
    resid = Fc - np.einsum("rmi,mik->rmk", Xc, theta)
    df = rcount - 1 - 6  # the ensemble mean and the 6 regressors of each force row
    s2 = np.einsum("rmk,rmk->mk", resid, resid) / df
    ginv = np.linalg.inv(gram)
    se = np.sqrt(np.einsum("mii->mi", ginv)[:, :, None] * s2[:, None, :])  # (m, 6, 2)
    K_t, B_t = -np.transpose(theta[:, 0:2], (0, 2, 1)), -np.transpose(theta[:, 2:4], (0, 2, 1))
    K_se, B_se = np.transpose(se[:, 0:2], (0, 2, 1)), np.transpose(se[:, 2:4], (0, 2, 1))
    t = (np.arange(-n_before, n_after)) / rate
    source = recs[0].source if len(recs) == 1 else f"{len(recs)} trials ({recs[0].source}, ...)"
    return TimeVaryingFit(t=t, K_t=K_t, K_t_se=K_se, B_t=B_t, B_t_se=B_se, tv_method="ensemble",
                          source=source, n_epochs=len(segs), metadata=dict(recs[0].metadata), df=float(df))


def _kalman_pass(z, H, q_diag, r_var, x0, p0, dt, smooth):
    from filterpy.kalman import KalmanFilter

    n = x0.size
    kf = KalmanFilter(dim_x=n, dim_z=2)
    kf.x = x0.copy()
    kf.P = p0.copy()
    kf.F = np.eye(n)
    kf.Q = np.diag(q_diag * dt)
    kf.R = np.eye(2) * r_var
    m = z.shape[0]
    xs, ps, loglik = np.empty((m, n)), np.empty((m, n, n)), 0.0
    for k in range(m):
        kf.predict()
        kf.update(z[k], H=H[k])
        loglik += kf.log_likelihood
        xs[k], ps[k] = kf.x, kf.P
    if not smooth:
        return None, None, loglik
    xs_s, ps_s, _, _ = kf.rts_smoother(xs, ps, Fs=[kf.F] * m, Qs=[kf.Q] * m)
    return xs_s, ps_s, loglik


def fit_kalman(recording: Recording, *, process_noise: float | None = None, cutoff: float = 30.0,
               rate: float = 100.0, grid: Sequence[float] = PROCESS_NOISE_GRID) -> TimeVaryingFit:
    """K(t), B(t) of one recording by a random-walk Kalman filter and RTS smoother (filterpy).

    Parameters
    ----------
    process_noise : float, optional
        q, the fractional random-walk rate per sqrt(s) of K, B and F0. Default:
        the maximum-likelihood value on `grid`.
    cutoff : float
        Low-pass on position and force, Hz.
    rate : float
        Rate of the filter's updates, Hz (default 100).
    """
    base = fit_dynamic(recording, cutoff=cutoff)
    xf, v, a, ff = filtered_kinematics(recording.t, recording.position, recording.force, cutoff=cutoff)
    step = max(1, int(round(recording.rate / rate)))
    trim = int(np.ceil(3.0 / cutoff * recording.rate))
    idx = np.arange(trim, recording.t.size - trim, step)
    if idx.size < 20:
        raise RecordingError(f"{recording.source}: too short for a time-varying fit")
    d = xf[idx] - xf[idx].mean(axis=0)
    z = ff[idx]
    m = idx.size
    H = np.zeros((m, 2, 14))
    for row in range(2):
        H[:, row, row] = 1.0
        H[:, row, 2 + 2 * row : 4 + 2 * row] = -d
        H[:, row, 6 + 2 * row : 8 + 2 * row] = -v[idx]
        H[:, row, 10 + 2 * row : 12 + 2 * row] = -a[idx]
    x0 = np.concatenate([base.F0, base.K.ravel(), base.B.ravel(), base.M.ravel()])
    scale_k = max(np.linalg.norm(base.K) / 2, 1e-6)
    scale_b = max(np.linalg.norm(base.B) / 2, 1e-6)
    scale_f = max(float(np.std(z)), 1e-6)
    block = np.concatenate([[scale_f] * 2, [scale_k] * 4, [scale_b] * 4, [0.0] * 4])
    r_var = float(np.mean(base.residuals**2))
    p0 = np.diag(np.concatenate([[scale_f**2] * 2, [scale_k**2] * 4, [scale_b**2] * 4,
                                 np.maximum(np.diag(base.cov)[[5, 6, 12, 13]], 1e-12)]))
    dt = step / recording.rate
    logliks: dict[float, float] = {}
    if process_noise is None:
        for q in grid:
            logliks[float(q)] = _kalman_pass(z, H, (q * block) ** 2 + 1e-18, r_var, x0, p0, dt, False)[2]
        process_noise = max(logliks, key=logliks.get)
    elif not process_noise > 0:
        raise DesignError(f"invalid value for the 'process_noise' parameter: expected > 0, but got {process_noise!r}")
    xs, ps, ll = _kalman_pass(z, H, (process_noise * block) ** 2 + 1e-18, r_var, x0, p0, dt, True)
    logliks.setdefault(float(process_noise), ll)
    sd = np.sqrt(np.clip(np.einsum("mii->mi", ps), 0, None))
    return TimeVaryingFit(t=recording.t[idx], K_t=xs[:, 2:6].reshape(m, 2, 2), K_t_se=sd[:, 2:6].reshape(m, 2, 2),
                          B_t=xs[:, 6:10].reshape(m, 2, 2), B_t_se=sd[:, 6:10].reshape(m, 2, 2), tv_method="kalman",
                          source=recording.source, process_noise=float(process_noise), log_likelihoods=logliks,
                          n_epochs=len(recording.epochs) if recording.phase is not None else 0,
                          metadata=dict(recording.metadata))

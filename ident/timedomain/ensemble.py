"""Time-varying stiffness K(t) (and B(t)) during movement or changing co-contraction.

Two estimators:

- `fit_ensemble`: ensemble regression across repeated trials aligned on the
  perturbation onset (epoch 0's onset). At each instant the deviations of the
  trials' forces from their ensemble mean are regressed on the deviations of
  displacement, velocity and acceleration: F_r(t) - <F>(t) =
  -K(t) (x_r - <x>) - B(t) (v_r - <v>) - M(t) (a_r - <a>), across trials r. It
  needs more trials than the 6 regressors of each force row; its bands take
  t quantiles with R - 7 degrees of freedom (R trials).
- `fit_kalman` (in `ident.timedomain.kalman`): one recording, (F0, K, B, M) as a random
  walk with per-group process noise and a 2x2 measurement covariance by
  maximum likelihood, coloured noise pre-whitened; filterpy's KalmanFilter
  and RTS smoother. Its result is a `TimeVaryingFit` too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from protocols.errors import DesignError, RecordingError
from protocols.recording import Recording

from ..checks import check_excitation
from ..kinematics import filtered_kinematics
from ..stiffness import Stiffness

__all__ = ["TimeVaryingFit", "fit_ensemble"]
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
    process_noise_groups: dict[str, float] | None = None  # Kalman: q of each drifting group
    measurement_cov: NDArray[np.float64] | None = None  # Kalman: 2x2 R of the whitened force noise, N^2
    whitening_order: int | None = None  # Kalman: VAR order of the pre-whitening (0: white)
    eiv_correction: float | None = None  # Kalman: encoder noise's share of the regressors' information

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
        from ..inference import fit_json

        lo, hi = self.bands(alpha)
        out = fit_json(method=self.method, n_epochs=self.n_epochs, stiffness=self.stiffness,
                       K_se=np.sqrt(np.mean(self.K_t_se**2, axis=0)), curl_se=None, curl_p=None, curl_ci=None,
                       alpha=alpha, min_ratio=min_ratio, source=self.source, B=self.B_t.mean(axis=0))
        return {
            **out,
            "tv_method": self.tv_method, "process_noise": self.process_noise, "band_df": self.df,
            "process_noise_groups": self.process_noise_groups,
            "measurement_cov": None if self.measurement_cov is None else np.asarray(self.measurement_cov).tolist(),
            "whitening_order": self.whitening_order, "eiv_share": self.eiv_correction,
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

"""Time-varying stiffness K(t) (and B(t)) during movement or changing co-contraction.

Both work in d = 1, 2 or 3 coordinates (a joint, the plane, space); K(t) is (m, d, d), and for d > 1
the curl of K(t) (the number Kyx - Kxy in the plane, the axial vector [K32 - K23, K13 - K31, K21 - K12]
in space) comes with its own pointwise bands (`TimeVaryingFit.curl_bands`). Two estimators:

- `fit_ensemble`: ensemble regression across repeated trials aligned on the
  perturbation onset (epoch 0's onset). At each instant the deviations of the
  trials' forces from their ensemble mean are regressed on the deviations of
  displacement, velocity and acceleration: F_r(t) - <F>(t) =
  -K(t) (x_r - <x>) - B(t) (v_r - <v>) - M(t) (a_r - <a>), across trials r. It
  needs more trials than the 3 d regressors of each force row (6 in the plane);
  its bands take t quantiles with R - 1 - 3 d degrees of freedom (R trials; R - 7
  in the plane), the curl's too (its variance mixes the force rows' residual
  covariances, whose Satterthwaite df is at least R - 1 - 3 d: the bands are
  at worst slightly conservative).
- `fit_kalman` (in `ident.timedomain.kalman`): one recording, (F0, K, B, M) as a random
  walk with per-group process noise and a d x d measurement covariance by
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
from ..stiffness import CURL_CONTRASTS, Stiffness
from ..text import entry_names, units_of

__all__ = ["TimeVaryingFit", "fit_ensemble"]
_Z95 = 1.959963984540054


@dataclass(frozen=True, eq=False)
class TimeVaryingFit:
    """K(t) (and B(t)) with standard errors; arrays of shape (m, d, d) at times `t` (s), d = 1, 2 or 3.

    `curl_t_cov` (m, c, c) is the covariance of the curl's c components at each instant (c = 1 in the
    plane, 3 in space; None for d = 1).
    """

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
    measurement_cov: NDArray[np.float64] | None = None  # Kalman: d x d R of the whitened force noise, N^2
    whitening_order: int | None = None  # Kalman: VAR order of the pre-whitening (0: white)
    eiv_correction: float | None = None  # Kalman: encoder noise's share of the regressors' information
    curl_t_cov: NDArray[np.float64] | None = None  # (m, c, c): the curl's covariance at each instant (d > 1)

    method = "timevarying"

    @property
    def dof(self) -> int:
        """The number of coordinates d (K(t) is (m, d, d))."""
        return int(self.K_t.shape[1])

    @property
    def K(self) -> NDArray[np.float64]:
        """Time average of K(t) (N/m; N m/rad for a joint)."""
        return self.K_t.mean(axis=0)

    @property
    def stiffness(self) -> Stiffness:
        return Stiffness(self.K)

    def _quantile(self, alpha: float) -> float:
        from scipy import stats

        return float(stats.norm.ppf(1 - alpha / 2) if self.df is None else stats.t.ppf(1 - alpha / 2, self.df))

    def bands(self, alpha: float = 0.05) -> tuple[NDArray, NDArray]:
        """Pointwise (1 - alpha) bands of K(t): (lower, upper), each (m, d, d); t(`df`) quantiles, else normal."""
        z = self._quantile(alpha)
        return self.K_t - z * self.K_t_se, self.K_t + z * self.K_t_se

    @property
    def curl_t(self) -> NDArray[np.float64] | None:
        """The curl of K(t): (m,) in the plane (Kyx - Kxy), (m, 3) in space ([K32 - K23, K13 - K31,
        K21 - K12]); None for one coordinate."""
        if self.dof == 1:
            return None
        c = self.K_t.reshape(self.t.size, -1) @ CURL_CONTRASTS[self.dof].T
        return c[:, 0] if self.dof == 2 else c

    @property
    def curl_t_se(self) -> NDArray[np.float64] | None:
        """Standard errors of `curl_t`, same shape; None for one coordinate or without `curl_t_cov`."""
        if self.dof == 1 or self.curl_t_cov is None:
            return None
        se = np.sqrt(np.clip(np.einsum("mii->mi", self.curl_t_cov), 0.0, None))
        return se[:, 0] if self.dof == 2 else se

    def curl_bands(self, alpha: float = 0.05) -> tuple[NDArray, NDArray] | tuple[None, None]:
        """Pointwise (1 - alpha) bands of the curl over time, per component: (lower, upper), each the shape
        of `curl_t`; the quantiles of `bands`. (None, None) for one coordinate."""
        se = self.curl_t_se
        if se is None:
            return None, None
        z = self._quantile(alpha)
        return self.curl_t - z * se, self.curl_t + z * se

    def conf_int(self, alpha: float = 0.05) -> NDArray[np.float64]:
        lo, hi = self.bands(alpha)
        return np.stack([lo, hi], axis=-1)

    def to_dict(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> dict[str, Any]:
        """`fit --json`'s object: `fit_json`'s keys for the time-averaged K (no curl keys for one coordinate),
        then K(t) and its bands (rows: K row by row), and for d > 1 the curl over time and its bands
        (`curl_t`: numbers in the plane, 3-vectors in space)."""
        from ..inference import fit_json

        lo, hi = self.bands(alpha)
        dd = self.dof * self.dof
        out = fit_json(method=self.method, n_epochs=self.n_epochs, stiffness=self.stiffness,
                       K_se=np.sqrt(np.mean(self.K_t_se**2, axis=0)), curl_se=None, curl_p=None, curl_ci=None,
                       alpha=alpha, min_ratio=min_ratio, source=self.source, B=self.B_t.mean(axis=0),
                       coordinates=self.metadata.get("coordinates", "endpoint"))
        out = {
            **out,
            "tv_method": self.tv_method, "process_noise": self.process_noise, "band_df": self.df,
            "process_noise_groups": self.process_noise_groups,
            "measurement_cov": None if self.measurement_cov is None else np.asarray(self.measurement_cov).tolist(),
            "whitening_order": self.whitening_order, "eiv_share": self.eiv_correction,
            "t": self.t.tolist(), "K_t": self.K_t.reshape(-1, dd).tolist(),
            "K_t_lo": lo.reshape(-1, dd).tolist(), "K_t_hi": hi.reshape(-1, dd).tolist(),
        }
        if self.dof > 1:
            c_lo, c_hi = self.curl_bands(alpha)
            out["curl_t"] = self.curl_t.tolist()
            out["curl_t_lo"] = None if c_lo is None else c_lo.tolist()
            out["curl_t_hi"] = None if c_hi is None else c_hi.tolist()
        return out

    def _curl_names(self) -> list[str]:
        return ["curl"] if self.dof == 2 else [f"curl_{a}" for a in "xyz"]

    def to_frame(self, *, alpha: float = 0.05, min_ratio: float = 0.05):
        """One row per instant: t, K entries ('K' for one coordinate, 'Kxx', 'Kxy', ... otherwise) and their
        bands, then for d > 1 the curl ('curl'; 'curl_x', 'curl_y', 'curl_z' in space) and its bands."""
        import pandas as pd

        lo, hi = self.bands(alpha)
        data = {"t": self.t}
        for name, i, j in entry_names(self.dof):
            data[name], data[f"{name}_lo"], data[f"{name}_hi"] = self.K_t[:, i, j], lo[:, i, j], hi[:, i, j]
        if self.dof > 1:
            c_lo, c_hi = self.curl_bands(alpha)
            curl = self.curl_t.reshape(self.t.size, -1)
            for c, name in enumerate(self._curl_names()):
                data[name] = curl[:, c]
                if c_lo is not None:
                    data[f"{name}_lo"] = c_lo.reshape(self.t.size, -1)[:, c]
                    data[f"{name}_hi"] = c_hi.reshape(self.t.size, -1)[:, c]
        return pd.DataFrame(data)

    def summary(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
        lo, hi = self.bands(alpha)
        unit = units_of(self.metadata)["K"]
        band = f"{100 * (1 - alpha):g}% band"
        names = [name for name, _, _ in entry_names(self.dof)]
        header = "    t (s)" + f"{names[0]:>11}" + "".join(f"{name:>15}" for name in names[1:])
        lines = [f"springlike time-varying fit ({self.tv_method}): {self.source}",
                 f"{self.t.size} instants from {self.t[0]:.2f} to {self.t[-1]:.2f} s"
                 + (f"; process noise q = {self.process_noise:g} /sqrt(s)" if self.process_noise else ""),
                 "", f"{header}   ({unit}, {band})"]
        rows = np.linspace(0, self.t.size - 1, min(9, self.t.size)).astype(int)
        for k in rows:
            cells = [f"{self.K_t[k, i, j]:7.1f} +/-{(hi[k, i, j] - lo[k, i, j]) / 2:5.1f}"
                     for _, i, j in entry_names(self.dof)]
            lines.append(f"  {self.t[k]:7.2f}  " + "  ".join(cells))
        c_lo, c_hi = self.curl_bands(alpha)
        if c_lo is not None:  # the curl over time, per component
            curl_names = self._curl_names()
            curl = self.curl_t.reshape(self.t.size, -1)
            half = ((c_hi - c_lo) / 2).reshape(self.t.size, -1)
            lines += ["", "    t (s)" + f"{curl_names[0]:>11}" + "".join(f"{n:>15}" for n in curl_names[1:])
                      + f"   ({unit}, {band})"]
            for k in rows:
                lines.append(f"  {self.t[k]:7.2f}  " + "  ".join(f"{curl[k, c]:7.1f} +/-{half[k, c]:5.1f}"
                                                                 for c in range(curl.shape[1])))
        return "\n".join(lines)


def fit_ensemble(recordings: Recording | Sequence[Recording], *, cutoff: float = 30.0, before: float = 0.2,
                 after: float | None = None) -> TimeVaryingFit:
    """Ensemble regression across repeated trials aligned on perturbation onset.

    Parameters
    ----------
    recordings : Recording or sequence of Recording
        Repeated trials of one dimension d (at least 3 d + 2: 5 for a joint, 8 in the plane, 11 in
        space), each aligned on its first epoch's onset; or one recording whose epochs are the trials.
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
    dof = recs[0].dof
    if any(r.dof != dof for r in recs):
        raise RecordingError(f"ensemble regression needs trials of one dimension, got {sorted({r.dof for r in recs})}")
    n_reg = 3 * dof  # displacement, velocity and acceleration of each coordinate
    if len(segs) < n_reg + 2:
        raise DesignError(f"ensemble regression needs at least {n_reg + 2} repeated trials ({n_reg} regressors per "
                          f"force row), got {len(segs)}")
    rate = recs[0].rate
    if any(abs(r.rate - rate) > 1e-6 * rate for r in recs):
        raise RecordingError("ensemble regression needs trials at one sampling rate")
    n_before = int(round(before * rate))
    room = min(i1 - i0 for i0, i1, _ in segs)
    n_after = room if after is None else min(room, int(round(after * rate)))
    if any(i0 - n_before < 0 for i0, _, _ in segs) or n_after < 2:
        raise RecordingError("trials are too short for the requested window around the onset")
    sl = [slice(i0 - n_before, i0 + n_after) for i0, _, _ in segs]
    X = np.stack([np.concatenate([a[0][w], a[1][w], a[2][w]], axis=1) for (_, _, a), w in zip(segs, sl)])  # (R, m, 3d)
    F = np.stack([a[3][w] for (_, _, a), w in zip(segs, sl)])  # (R, m, d)
    Xc, Fc = X - X.mean(axis=0), F - F.mean(axis=0)
    rcount = Xc.shape[0]
    gram = np.einsum("rmi,rmj->mij", Xc, Xc)
    theta = np.linalg.solve(gram, np.einsum("rmi,rmk->mik", Xc, Fc))  # (m, 3d, d)
    resid = Fc - np.einsum("rmi,mik->rmk", Xc, theta)
    df = rcount - 1 - n_reg  # the ensemble mean and the 3d regressors of each force row
    s2 = np.einsum("rmk,rmk->mk", resid, resid) / df
    ginv = np.linalg.inv(gram)
    se = np.sqrt(np.einsum("mii->mi", ginv)[:, :, None] * s2[:, None, :])  # (m, 3d, d)
    K_t, B_t = -np.transpose(theta[:, 0:dof], (0, 2, 1)), -np.transpose(theta[:, dof : 2 * dof], (0, 2, 1))
    K_se, B_se = np.transpose(se[:, 0:dof], (0, 2, 1)), np.transpose(se[:, dof : 2 * dof], (0, 2, 1))
    curl_cov = None
    if dof > 1:  # Cov(K_ij, K_pq) = Sigma_ip (X'X)^-1_jq, Sigma the force rows' residual covariance
        sigma = np.einsum("rmk,rml->mkl", resid, resid) / df
        m = sigma.shape[0]
        cov_k = np.einsum("mip,mjq->mijpq", sigma, ginv[:, :dof, :dof]).reshape(m, dof * dof, dof * dof)
        c = CURL_CONTRASTS[dof]
        curl_cov = np.einsum("ci,mij,dj->mcd", c, cov_k, c)
    t = (np.arange(-n_before, n_after)) / rate
    source = recs[0].source if len(recs) == 1 else f"{len(recs)} trials ({recs[0].source}, ...)"
    return TimeVaryingFit(t=t, K_t=K_t, K_t_se=K_se, B_t=B_t, B_t_se=B_se, tv_method="ensemble",
                          source=source, n_epochs=len(segs), metadata=dict(recs[0].metadata), df=float(df),
                          curl_t_cov=curl_cov)

"""Mussa-Ivaldi's static estimator of endpoint stiffness.

Per epoch i, the displacement d_i and force f_i are hold-window means minus
baseline-window means (baseline: the last 0.2 s before the epoch's onset;
hold window: the last half of the hold phase). Then f_i = -K d_i + e_i, with
e_i ~ N(0, Sigma), is a multivariate regression: each force row has its own
least-squares fit on the same design D, vec K = (Kxx, Kxy, Kyx, Kyy).

Covariance (``cov``):

- ``robust`` (the default): the CR2 sandwich over epochs with Bell-McCaffrey
  degrees of freedom for every entry and for the curl (`ident.robust`), both
  under a working model fitted by REML to the residuals: a common noise
  covariance plus trial-to-trial variability of the stiffness gain,
  Omega_i = Sigma + v (K d_i)(K d_i)^T. It holds under that variability
  (heteroskedastic epochs) and anisotropic, cross-correlated force noise, is
  exactly unbiased when the working model is right, and stays consistent when
  it is not. The curl test and the intervals take the exact null distribution
  of each CR2 t statistic under that fitted working model (`ident.exact`;
  Bell-McCaffrey's t was conservative under gain variability, size 0.02-0.04).
  The Huber variant adjusts with one common covariance of its weighted
  residuals and keeps t at the Bell-McCaffrey df.
- ``classical``: Sigma-hat (x) (D^T D)^-1 with Sigma-hat = E^T E / (n - 2) and
  Satterthwaite degrees of freedom for the curl (`ident.inference`); entries
  take t(n - 2). Right only when every epoch has the same residual covariance.

Variants: ``unconstrained`` (4 parameters), ``symmetric`` (3; Kxy = Kyx,
feasible GLS with the unconstrained Sigma-hat), ``pd`` (Ks positive
semi-definite), ``tls`` (total least squares) and ``huber`` (robust); see
`ident.static.variants`. The curl test (see `ident.inference`) is that of the
unconstrained fit, except for ``huber``, whose weighted fit gives its own.
The classical nested F-test of the symmetric against the unconstrained model
(`StaticFit.curl_f_test`) is the same hypothesis; `StaticFit.curl_bootstrap_ci`
resamples epochs.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocols.epochs import Epoch
from protocols.errors import ConditioningWarning, DataWarning, DesignError, RecordingError
from protocols.recording import Recording

from ..checks import check_excitation, column_median
from ..inference import f_sf, satterthwaite_df, t_ppf, t_test
from ..exact import ExactReference
from ..robust import bm_dfs, cr2_cov, leverages, working_model
from ..stiffness import CURL_CONTRASTS, Stiffness
from .limits import COND_RANK, COND_WARN

__all__ = ["EpochMeans", "epoch_means", "StaticFit", "fit_static", "VARIANTS", "COV_TYPES"]

VARIANTS = ("unconstrained", "symmetric", "pd", "tls", "huber")
COV_TYPES = ("robust", "classical")
_C_CURL = CURL_CONTRASTS[2][0]  # curl = Kyx - Kxy on vec K (the plane)


@dataclass(frozen=True, eq=False)
class EpochMeans:
    """Baseline-subtracted hold means per epoch.

    Attributes
    ----------
    displacement : ndarray (n, d)
        d_i, m (rad for a joint).
    force : ndarray (n, d)
        f_i, N (N m).
    epochs : tuple of Epoch
    baseline_window, hold_windows : float, ndarray (n,)
        Window durations, s.
    """

    displacement: NDArray[np.float64]
    force: NDArray[np.float64]
    epochs: tuple[Epoch, ...]
    baseline_window: float
    hold_windows: NDArray[np.float64]
    noise_sd: NDArray[np.float64] | None = None  # (2, d): SD of each epoch mean, rows position (m), force (N)


def epoch_means(recording: Recording, *, baseline_window: float = 0.2, hold_fraction: float = 0.5) -> EpochMeans:
    """Hold-window minus baseline-window means of position and force, one row per epoch.

    Epochs that start less than `baseline_window` after the recording's start
    (a time range cut in just before them) are dropped with a DataWarning.

    Raises
    ------
    RecordingError
        If an epoch's baseline window overlaps the previous epoch (the rest is
        too short) or an epoch has fewer than 2 hold-window samples.
    """
    if not 0 < hold_fraction <= 1:
        raise RecordingError(f"invalid value for the 'hold_fraction' parameter: expected in (0, 1], but got {hold_fraction!r}")
    if not baseline_window > 0:
        raise RecordingError(f"invalid value for the 'baseline_window' parameter: expected > 0 s, but got {baseline_window!r}")
    t = recording.t
    half_dt = 0.5 / recording.rate
    epochs = tuple(recording.epochs)
    early = [e for e in epochs if e.onset - baseline_window < t[0] - half_dt]
    if early:
        warnings.warn(
            f"{recording.source}: dropped {len(early)} epoch(s) (first: epoch {early[0].index} at "
            f"t = {early[0].onset:.3f} s) with less than the {baseline_window:g} s baseline window before them",
            DataWarning, stacklevel=3)
        epochs = tuple(e for e in epochs if e.onset - baseline_window >= t[0] - half_dt)
    if not epochs:
        raise DesignError(f"{recording.source}: no epochs with a full baseline window (no 'ramp'/'hold' phases "
                          f"at least {baseline_window:g} s after the start); nothing to fit")
    onset = np.array([e.onset for e in epochs])
    h_end = np.array([e.hold_end for e in epochs])
    h_dur = np.array([e.hold_duration for e in epochs])
    b0 = np.searchsorted(t, onset - baseline_window - half_dt, side="left")
    b1 = np.searchsorted(t, onset - half_dt, side="left")
    h0 = np.searchsorted(t, h_end - hold_fraction * h_dur - half_dt, side="left")
    h1 = np.searchsorted(t, h_end + half_dt, side="left")
    if recording.epoch is not None:
        inside = np.concatenate([[0], np.cumsum(recording.epoch >= 0)])
        overlap = np.flatnonzero(inside[b1] - inside[b0] > 0)
        if overlap.size:
            e = epochs[overlap[0]]
            raise RecordingError(
                f"{recording.source}: the {baseline_window:g} s baseline window of epoch {e.index} "
                f"(onset {e.onset:.3f} s) overlaps the previous epoch; the rest between epochs is too short"
            )
    short = np.flatnonzero(h1 - h0 < 2)
    if short.size:
        e = epochs[short[0]]
        raise RecordingError(f"{recording.source}: epoch {e.index} has fewer than 2 samples in its hold window")
    empty = np.flatnonzero(b1 - b0 < 1)
    if empty.size:
        e = epochs[empty[0]]
        raise RecordingError(f"{recording.source}: the {baseline_window:g} s baseline window of epoch {e.index} "
                             f"holds no sample (the samples are {1 / recording.rate:g} s apart); "
                             "widen --baseline-window")
    data = np.column_stack([recording.position, recording.force])
    dof = recording.dof
    cs = np.vstack([np.zeros(2 * dof), np.cumsum(data - data[0], axis=0)])
    base = (cs[b1] - cs[b0]) / (b1 - b0)[:, None]
    hold = (cs[h1] - cs[h0]) / (h1 - h0)[:, None]
    diff = hold - base
    # white-noise level of the samples from first differences (robust to slow trends), per channel
    white = 1.4826 * column_median(np.abs(np.diff(data, axis=0))) / np.sqrt(2.0)
    per_mean = white * np.sqrt(np.mean(1.0 / (h1 - h0) + 1.0 / (b1 - b0)))
    return EpochMeans(displacement=diff[:, :dof], force=diff[:, dof:], epochs=epochs,
                      baseline_window=float(baseline_window), hold_windows=hold_fraction * h_dur,
                      noise_sd=per_mean.reshape(2, dof))


def _check_design(d: NDArray[np.float64], epochs: tuple[Epoch, ...], source: str) -> float:
    n, dof = d.shape
    if n < dof + 1:
        need = {1: "2 epochs", 2: "3 epochs in 2 or more directions", 3: "4 epochs in 3 or more directions"}[dof]
        raise DesignError(f"{source}: {n} epoch(s); the static fit needs at least {need}")
    s = np.linalg.svd(d, compute_uv=False)
    if s[0] == 0 or s[-1] * COND_RANK <= s[0]:
        if dof == 1:
            raise DesignError(f"{source}: all {n} epoch displacements are zero; K cannot be identified")
        if dof == 3:
            raise DesignError(f"{source}: all {n} epoch displacements lie in one plane (or on one line); K cannot be "
                              "identified in 3-D: perturb in at least three non-coplanar directions")
        angles = sorted({round(float(np.degrees(np.arctan2(y, x))) % 180.0, 1) for x, y in d if x or y})
        along = f"along {angles[0]:g} deg" if angles else "of zero size"
        raise DesignError(
            f"{source}: all {n} epoch displacements lie on one line ({along}); K cannot be identified: "
            "perturb in at least two non-collinear directions"
        )
    cond = float(s[0] / s[-1])
    if cond > COND_WARN:
        warnings.warn(f"{source}: displacement design is ill-conditioned (condition number {cond:.3g}); "
                      "K is imprecise across the weak direction", ConditioningWarning, stacklevel=3)
    return cond


@dataclass(frozen=True, eq=False)
class StaticFit:
    """Result of the static (Mussa-Ivaldi) fit, in d = 1, 2 or 3 coordinates.

    Attributes
    ----------
    params : ndarray (d, d)
        Estimated K, N/m (N m/rad for a joint).
    cov : ndarray (d^2, d^2)
        Covariance of vec K (row-major: Kxx, Kxy, Kyx, Kyy in the plane), (N/m)^2.
    sigma : ndarray (d, d)
        Residual covariance of the epoch forces, N^2 (n - d degrees of freedom).
    residuals : ndarray (n, d)
        f_i + K d_i, N.
    means : EpochMeans
        The regression data.
    variant : str
        'unconstrained', 'symmetric', 'pd', 'tls' or 'huber'.
    curl_se, curl_df : float, ndarray (3,) or None
        Standard error and degrees of freedom of the curl (unconstrained fit's): a number in the plane, one
        per component of the axial vector in space, None for a joint.
    cov_type : str
        'robust' (CR2, Bell-McCaffrey df), 'classical' (Sigma (x) (D^T D)^-1) or
        'bootstrap' (tls: epoch bootstrap).
    K_df : ndarray (d, d)
        Degrees of freedom of each entry's t interval (robust: Bell-McCaffrey's, of
        the entry's variance).
    reference : ExactReference or None
        The robust unweighted fit's exact reference of each entry's and each curl component's
        CR2 t statistic under the working model (`ident.exact`): the p-value (in the plane) and the
        intervals come from it instead of t at the Bell-McCaffrey df.
    wald : WaldReference or None
        In space: the reference distribution of the joint test of Ka = 0 under the working model
        (`ident.wald`).
    condition_number : float
        Of the displacement design.
    source : str
    metadata : dict
    """

    params: NDArray[np.float64]
    cov: NDArray[np.float64]
    sigma: NDArray[np.float64]
    residuals: NDArray[np.float64]
    means: EpochMeans
    variant: str
    curl_se: Any
    curl_df: Any
    condition_number: float
    source: str
    metadata: dict[str, Any] = field(default_factory=dict)
    weights: NDArray[np.float64] | None = None  # huber: final epoch weights
    cov_type: str = "classical"
    K_df: NDArray[np.float64] | None = None
    boot_dropped: int = 0  # tls: degenerate bootstrap resamples left out
    reference: ExactReference | None = None  # robust, unweighted: exact CR2 references of the entries and curl
    wald: Any = None  # 3-D: the joint curl test's reference (`ident.wald.WaldReference`)

    method = "static"

    @cached_property
    def stiffness(self) -> Stiffness:
        return Stiffness(self.params)

    @property
    def K(self) -> NDArray[np.float64]:
        return self.params

    @property
    def dof(self) -> int:
        return int(self.params.shape[0])

    @property
    def n_epochs(self) -> int:
        return int(self.means.displacement.shape[0])

    @cached_property
    def K_se(self) -> NDArray[np.float64]:
        """Standard errors of the K entries, N/m."""
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None)).reshape(self.dof, self.dof)

    @property
    def df_resid(self) -> int:
        """Residual degrees of freedom of each force row, n - d."""
        return self.n_epochs - self.dof

    @property
    def curl_cov(self) -> NDArray[np.float64] | None:
        """Covariance of the curl's components (1 x 1 in the plane, 3 x 3 in space; None for a joint)."""
        c = CURL_CONTRASTS[self.dof]
        return None if c.shape[0] == 0 else c @ self.cov @ c.T

    def conf_int(self, alpha: float = 0.05) -> NDArray[np.float64]:
        """(1 - alpha) intervals of the K entries, shape (d, d, 2): [..., 0] lower, [..., 1] upper, N/m.

        With the exact reference (the robust unweighted fit), each entry's critical
        value is its CR2 t statistic's under the working model; otherwise t at the
        entry's degrees of freedom (`K_df`: Bell-McCaffrey for the robust covariance,
        n - d for the classical one).
        """
        d = self.dof
        if self.reference is not None:  # the curl's critical values too, found with the entries' (`critical_many`)
            n_forms = d * d + CURL_CONTRASTS[d].shape[0]
            crit = self.reference.critical_many(range(n_forms), alpha)[: d * d].reshape(d, d)
        else:
            df = self.K_df if self.K_df is not None else np.full((d, d), float(self.df_resid))
            crit = t_ppf(1 - alpha / 2, df)
        half = crit * self.K_se
        return np.stack([self.params - half, self.params + half], axis=-1)

    @property
    def curl(self):
        return self.stiffness.curl

    def curl_test(self, alpha: float = 0.05):
        """p-value of H0: curl = 0 and the (1 - alpha) CI of the curl (N/m).

        In the plane: (p, (lo, hi)); with the exact reference, p is P(|T| > |curl / SE|) and the CI
        curl -/+ q SE under the CR2 statistic's own null distribution (`ident.exact`). In space: the p of
        the joint test of Ka = 0 (Wald's W against its reference under the working model, `ident.wald`;
        an F(3, n - 3) approximation when there is none) and one interval per component, shape (3, 2).
        For a joint: (None, None). The symmetric variant imposes curl = 0: p is None and the CI zero.
        """
        d = self.dof
        if d == 1:
            return None, None
        if d == 3:
            return self._curl_test_3d(alpha)
        if self.variant == "symmetric":
            return None, (0.0, 0.0)
        if self.reference is not None and self.curl_se > 0:
            p = self.reference.sf(d * d, self.curl / self.curl_se)
            # with the entries' critical values, found together (`critical_many`): the intervals then cost nothing
            half = self.reference.critical_many(range(d * d + 1), alpha)[d * d] * self.curl_se
            return p, (self.curl - half, self.curl + half)
        return t_test(self.curl, self.curl_se, self.curl_df, alpha=alpha)

    def _curl_test_3d(self, alpha: float):
        from ..wald import wald_statistic

        if self.variant == "symmetric":
            return None, np.zeros((3, 2))
        curl, se = np.asarray(self.curl), np.asarray(self.curl_se, dtype=float)
        w_obs = wald_statistic(curl, self.curl_cov)
        if self.wald is not None:
            p = self.wald.sf(w_obs)
        else:
            p = float(f_sf(w_obs / 3.0, 3, max(self.df_resid, 1)))
        if self.reference is not None:
            crit = self.reference.critical_many(range(12), alpha)[9:]
        else:
            crit = t_ppf(1 - alpha / 2, np.asarray(self.curl_df, dtype=float))
        return p, np.column_stack([curl - crit * se, curl + crit * se])

    def curl_f_test(self) -> tuple[float | None, float | None]:
        """Classical nested F-test of the symmetric model against the unconstrained one (the plane): (F, p).

        With Sigma-hat fixed, F = (RSS_sym - RSS_unc) / (RSS_unc / (2 (n - 2))) in the
        Sigma-hat^-1 metric; its reference is F(1, nu) with the classical Satterthwaite
        df nu. It assumes homoskedastic epochs (the classical covariance), under which
        it equals the classical t-test; the default robust curl test does not.
        """
        if self.variant not in ("unconstrained",) or self.dof != 2:
            return None, None
        d, f = self.means.displacement, self.means.force
        sinv = np.linalg.inv(self.sigma)
        k_sym, _ = _symmetric_gls(d, f, self.sigma)
        rss = lambda k: float(np.einsum("ij,jk,ik->", f + d @ k.T, sinv, f + d @ k.T))  # noqa: E731
        rss_unc = rss(self.params)
        stat = (rss(k_sym) - rss_unc) / (rss_unc / (2 * (self.n_epochs - 2)))
        c = np.linalg.inv(d.T @ d)
        cx, cy = _C_CURL[:2], _C_CURL[2:]
        q = np.array([[cx @ c @ cx, cx @ c @ cy], [cy @ c @ cx, cy @ c @ cy]])
        return stat, float(f_sf(stat, 1, satterthwaite_df(self.sigma, q, self.n_epochs - 2)))

    def curl_bootstrap_ci(self, alpha: float = 0.05, *, n_boot: int = 2000, seed: int = 0):
        """Percentile CI of the curl from `n_boot` epoch resamples (seeded) of the least-squares fit: (lo, hi)
        in the plane, one row per component in space."""
        from ..stiffness import curl_of
        from .variants import bootstrap_ls

        if self.dof == 1:
            return None
        kb = bootstrap_ls(self.means.displacement, self.means.force, n_boot, seed)
        curls = np.array([curl_of(k) for k in kb])
        lo, hi = np.quantile(curls, [alpha / 2, 1 - alpha / 2], axis=0)
        if self.dof == 2:
            return float(lo), float(hi)
        return np.column_stack([lo, hi])

    def minus_calibration(self, empty: "StaticFit") -> "StaticFit":
        """This fit minus an empty-handle calibration's (`ident.robot.subtract_calibration`)."""
        import dataclasses

        from ..inference import satterthwaite_sum_df

        k_df = None
        if self.K_df is not None and empty.K_df is not None:
            k_df = satterthwaite_sum_df(self.K_se**2, self.K_df, empty.K_se**2, empty.K_df)
        curl_se = curl_df = None
        if self.curl_se is not None:
            curl_se = np.hypot(self.curl_se, empty.curl_se)
            curl_df = satterthwaite_sum_df(np.square(self.curl_se), self.curl_df, np.square(empty.curl_se),
                                           empty.curl_df)
            if self.dof == 2:
                curl_se, curl_df = float(curl_se), float(curl_df)
        return dataclasses.replace(
            self, params=self.params - empty.params, cov=self.cov + empty.cov,
            metadata={**self.metadata, "calibration": empty.source}, K_df=k_df,
            reference=None, wald=None,  # each fit's reference is of its own statistic, not of the difference's
            curl_se=curl_se, curl_df=curl_df)

    def to_frame(self, *, alpha: float = 0.05, min_ratio: float = 0.05):
        """One-row pandas DataFrame for batch tables."""
        from ..frames import fit_row

        return fit_row(self, alpha=alpha, min_ratio=min_ratio)

    def to_dict(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> dict[str, Any]:
        """The JSON object of the command line (DESIGN.md)."""
        from ..inference import fit_json

        p, ci = self.curl_test(alpha)
        curl_se = self.curl_se
        if self.variant == "symmetric" and self.dof > 1:
            curl_se = 0.0 if self.dof == 2 else [0.0, 0.0, 0.0]
        out = fit_json(method=self.method, n_epochs=self.n_epochs, stiffness=self.stiffness, K_se=self.K_se,
                       curl_se=curl_se, curl_p=p, curl_ci=ci, alpha=alpha, min_ratio=min_ratio, source=self.source,
                       coordinates=self.metadata.get("coordinates", "endpoint"))
        extra: dict[str, Any] = {"variant": self.variant, "cov_type": self.cov_type}
        if self.dof > 1:
            extra["curl_reference"] = ("exact" if self.reference is not None else "t") if self.dof == 2 else (
                "simulated Wald (working model)" if self.wald is not None else "F(3, n - 3)")
            extra["curl_df"] = None if self.variant == "symmetric" else (
                self.curl_df if self.dof == 2 else np.asarray(self.curl_df).tolist())
            if self.dof == 3:
                extra["curl_cov"] = self.curl_cov.tolist()
        extra["K_df"] = None if self.K_df is None else self.K_df.tolist()
        return {**out, **extra}

    def summary(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
        """A text summary a person reads."""
        from .summary import static_summary

        return static_summary(self, alpha=alpha, min_ratio=min_ratio)


def fit_static(recording: Recording, *, variant: str = "unconstrained", cov: str = "robust",
               baseline_window: float = 0.2, hold_fraction: float = 0.5) -> StaticFit:
    """Fit K from the epochs of a ramp-and-hold recording (Mussa-Ivaldi et al. 1985), in its d coordinates.

    Parameters
    ----------
    recording : Recording
        With phase labels (epochs).
    variant : {'unconstrained', 'symmetric', 'pd', 'tls', 'huber'}
    cov : {'robust', 'classical'}
        The covariance and the tests' degrees of freedom (see the module
        docstring); 'robust' by default. The tls variant always uses its
        epoch bootstrap.
    baseline_window : float
        Seconds before each onset averaged as the baseline (default 0.2).
    hold_fraction : float
        Trailing fraction of each hold phase averaged (default 0.5).

    Returns
    -------
    StaticFit

    Raises
    ------
    DesignError
        Too few epochs, or all displacements along one line (on one plane in space).
    RecordingError
        Missing epochs or windows, or a force that does not vary beyond its noise.

    Examples
    --------
    >>> import numpy as np
    >>> from protocols import ramp_and_hold
    >>> from synthetic import LinearSubject
    >>> rec = LinearSubject(K=[[300, 20], [20, 200]]).simulate(ramp_and_hold(), seed=1)
    >>> fit = fit_static(rec)
    >>> bool(np.all(np.abs(fit.K - [[300, 20], [20, 200]]) < 3 * fit.K_se))
    True
    """
    if variant not in VARIANTS:
        raise DesignError(f"invalid value for the 'variant' parameter: expected one of {', '.join(VARIANTS)}, but got {variant!r}")
    if cov not in COV_TYPES:
        raise DesignError(f"invalid value for the 'cov' parameter: expected one of {', '.join(COV_TYPES)}, but got {cov!r}")
    check_excitation(recording)
    m = epoch_means(recording, baseline_window=baseline_window, hold_fraction=hold_fraction)
    d, f = m.displacement, m.force
    cond = _check_design(d, m.epochs, recording.source)
    n, dof = d.shape
    entries = np.eye(dof * dof)  # contrasts picking each entry of vec K
    curl_c = CURL_CONTRASTS[dof]
    c = np.linalg.inv(d.T @ d)
    kt, *_ = np.linalg.lstsq(d, -f, rcond=None)  # -f = d K^T
    k_unc = kt.T
    resid = f + d @ k_unc.T
    sigma = resid.T @ resid / (n - dof)
    k, weights, boot_dropped, reference, wald = k_unc, None, 0, None, None
    if variant == "huber":
        from .variants import fit_huber

        k, work, weights = fit_huber(d, f)
    else:
        work = sigma
    r_fit = f + d @ k.T
    if cov == "robust":
        if weights is None:  # noise plus trial-to-trial gain variability (`ident.robust`)
            work = working_model(d, r_fit, k)
        cov_unc = cr2_cov(d, r_fit, weights, work)
        dfs = bm_dfs(d, np.vstack([curl_c, entries]), work, weights)
        curl_df, k_df = dfs[: len(curl_c)], dfs[len(curl_c) :].reshape(dof, dof)
        # Huber's weights depend on the data, which the exact reference would ignore; the tls and symmetric
        # variants have their own covariances
        if weights is None and variant in ("unconstrained", "pd"):
            reference = ExactReference(d, np.vstack([entries, curl_c]), work, start_df=[*k_df.ravel(), *curl_df])
    else:
        cov_unc = np.kron(work, np.linalg.inv(d.T @ (d * weights[:, None])) if weights is not None else c)
        nu = float(max(weights.sum() - dof, 1.0)) if weights is not None else n - dof
        curl_df = np.array([_classical_df(work, c, row, nu, dof) for row in curl_c])
        k_df = np.full((dof, dof), float(nu))
    if dof == 3 and variant in ("unconstrained", "pd", "huber"):
        from ..wald import WaldReference

        wald = WaldReference(d, curl_c, work, weights, cov=cov)
    cov_k = cov_unc
    cov_type = cov
    if variant == "symmetric":
        k, cov_k = _symmetric_gls(d, f, sigma, robust=cov == "robust")
    elif variant == "pd":
        from .variants import fit_pd

        k = fit_pd(d, f, sigma)
    elif variant == "tls":
        from .variants import fit_tls

        k, cov_k, boot_dropped = fit_tls(d, f, m.noise_sd[0], m.noise_sd[1], source=recording.source)
        cov_type = "bootstrap"
    curl_se = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", curl_c, cov_k, curl_c), 0.0, None))
    if dof == 1:
        curl_se, curl_df = None, None
    elif dof == 2:
        curl_se, curl_df = float(curl_se[0]), float(curl_df[0])
    r = f + d @ k.T
    return StaticFit(params=k, cov=cov_k, sigma=sigma, residuals=r, means=m, variant=variant, curl_se=curl_se,
                     curl_df=curl_df, condition_number=cond, source=recording.source,
                     metadata=dict(recording.metadata), weights=weights, cov_type=cov_type, K_df=k_df,
                     boot_dropped=boot_dropped, reference=reference, wald=wald)


def _classical_df(sigma: NDArray, c: NDArray, contrast: NDArray, nu: float, dof: int) -> float:
    """Satterthwaite df of a contrast's classical variance tr(Sigma-hat Q), Q_ab = c_a^T (D^T D)^-1 c_b
    (`ident.inference.satterthwaite_df`; c_a: the contrast's entries on force row a)."""
    rows = np.asarray(contrast, dtype=float).reshape(dof, dof)
    q = rows @ c @ rows.T
    return satterthwaite_df(sigma, q, nu)


def _symmetric_basis(dof: int) -> NDArray[np.float64]:
    """L with vec K = L phi, phi the free entries of a symmetric K (row-major upper triangle): (d^2, d(d+1)/2)."""
    pairs = [(r, c) for r in range(dof) for c in range(r, dof)]
    L = np.zeros((dof * dof, len(pairs)))
    for j, (r, c) in enumerate(pairs):
        L[r * dof + c, j] = L[c * dof + r, j] = 1.0
    return L


def _symmetric_gls(d, f, sigma, *, robust: bool = False):
    """K = K^T by GLS with Sigma-hat: information L^T (Sigma^-1 (x) D^T D) L.

    Covariance: the inverse information, or (robust) the sandwich over epochs of
    the scores s_i = L^T (Sigma^-1 e_i (x) d_i), each scaled by 1 / (1 - h_i) as in CR2.
    """
    dof = d.shape[1]
    L = _symmetric_basis(dof)
    sinv = np.linalg.inv(sigma)
    info = L.T @ np.kron(sinv, d.T @ d) @ L
    score = L.T @ np.kron(sinv, np.eye(dof)) @ np.concatenate([d.T @ -f[:, r] for r in range(dof)])
    cov_phi = np.linalg.inv(info)
    k = (L @ (cov_phi @ score)).reshape(dof, dof)
    if robust:
        e = f + d @ k.T
        room = np.clip(1.0 - leverages(d), 1e-10, None)
        s = ((e @ sinv)[:, :, None] * d[:, None, :]).reshape(-1, dof * dof) @ L / np.sqrt(room)[:, None]
        cov_phi = cov_phi @ (s.T @ s) @ cov_phi
    return k, L @ cov_phi @ L.T

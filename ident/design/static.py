"""Experiment design: the predicted precision of a protocol and its power to detect curl.

Static (Mussa-Ivaldi) estimate, for a schedule with epochs i of commanded hold
displacement d_i (m), hold window = the last half of the hold (n_h samples),
baseline window = 0.2 s before onset (n_b samples):

1. Noise of an epoch's force mean. The force noise has RMS s_F and
   autocorrelation rho(tau): white (rho = delta) or a first-order low-pass of
   corner f_c (rho = exp(-2 pi f_c |tau|)). The difference of the hold and
   baseline means then has variance
       v = s_F^2 [S_HH / n_h^2 + S_BB / n_b^2 - 2 S_HB / (n_h n_b)],
   S_XY = sum over j in X, k in Y of rho(t_j - t_k), computed exactly from the
   windows' sample times. White noise gives s_F^2 (1/n_h + 1/n_b).
2. Encoder noise s_x (white) makes the displacement means noisy by
   s_x^2 (1/n_h + 1/n_b) per axis; to first order it adds K Sigma_d K^T to the
   force residual (the small attenuation it also causes is ignored).
3. Trial-to-trial variability of the stiffness with coefficient of variation cv
   adds cv^2 (K d_i)(K d_i)^T to epoch i's residual (heteroskedastic).
4. Cov(vec K) = (I (x) C) [sum_i Omega_i (x) d_i d_i^T] (I (x) C), C = (D^T D)^-1,
   Omega_i the epoch's residual covariance (the sandwich; with no variability it
   is Sigma (x) C, the estimator's own formula). The curl's standard error is
   sqrt(c^T Cov c) for c picking Kyx - Kxy.
5. The estimator's own (robust, CR2) variance of the curl, V = sum_i (a_i^T e^_i)^2
   with a_i = A_i^T u_i (`ident.robust`), has the exact expectation
   E V = sum_i a_i^T [sum_j (I - P)_ij^2 Omega_j] a_i. With the adjustments A_i
   made from the true Omega_j, as the estimator makes them from its REML working
   model (noise plus gain variability), E V is the true variance; with the
   common-covariance adjustment 1 / sqrt(1 - h_i) it was up to 1.8 times larger
   under trial-to-trial variability at 8 epochs. The design reports both the true
   SD (`curl_se`) and sqrt(E V) (`reported_se`).
6. Power of the estimator's curl test at level alpha for a true curl of size
   delta. The test compares T = c^ / sqrt(V) with T's exact null distribution
   under the working model (`ident.exact`); with the true Omega_j in place of the
   estimator's REML one, T = (delta + a^T z) / sqrt(z^T G z) for standard normal
   z, and P(|T| > q) is a quadratic form's tail probability, which
   `StaticDesign.power` computes by a Rao-Blackwellised Monte Carlo (within
   0.004 of noncentral t where that is exact). This includes step 5's reported SE and the
   variance's df. (The approximation `power` takes V ~ E V chi2_nu / nu
   independent of c^ ~ N(delta, se^2), nu the Bell-McCaffrey df, so that
   P(|T| > t_crit) = P(|t'_nu(delta / se)| > t_crit sqrt(E V / se^2)), t'
   noncentral; the dynamic rows use it with a normal reference.) A curl of
   antisym_ratio r on a given Ks is delta = sqrt(2) r ||Ks||_F (since
   ||Ka||_F = sqrt(2) |ka| and curl = -2 ka).

In d = 1, 2 or 3 coordinates (a joint, the plane, space): steps 1-4 hold for any d, with Omega_i d x d,
Cov(vec K) d^2 x d^2 and C = (D^T D)^-1 d x d. The curl is tested as the fit tests it: step 6's t test in the
plane; in space the joint test of Ka = 0 (the three components of the axial vector, `CURL_CONTRASTS[3]`),
Wald's W = c^T V^-1 c with V the CR2 covariance of the components. Its power takes V's distribution in
Pustejovsky & Tipton's (2018) HTZ approximation: eta V ~ Wishart(eta, E V), eta matched to the total variance
of the normalised V, q (q + 1) / sum_st Var(D_st), D = (E V)^-1/2 V (E V)^-1/2 (each Var(D_st) exact under the
true Omega: the entries are Gaussian quadratic forms; for q = 1 eta is the Bell-McCaffrey df). Then
(eta - q + 1) / (eta q) W ~ F(q, eta - q + 1; lambda) with the noncentrality lambda = curl^T Sigma_c^-1 curl
from the curl vector and its predicted covariance Sigma_c, and the power is the noncentral F's tail beyond the
central F's (1 - alpha) quantile. A curl of a given ratio has |curl| = sqrt(2) r ||Ks||_F in space too; its
direction matters, and `StaticDesign.power(ratio)` takes the least favourable one (Sigma_c's largest
eigenvector), so the power is the smallest over directions. One coordinate has no curl (`StaticDesign.has_curl`
is False and `power` raises a `DesignError` saying so); its design is the SE of K alone.

Assumptions: epochs independent (noise correlation time much shorter than the
rest between epochs); the hold force has settled (no viscous or inertial
force in the hold window); a linear subject. The Monte Carlo of
``tests/benchmarks/bench_design_mc.py`` checks the formulas against the real
estimator on synthetic subjects.

Dynamic estimate, for a stochastic or multisine schedule: the design X of
(1, d, d', d'') from the schedule, filtered and thinned as `fit_dynamic` does;
with force noise of autocorrelation rho, Cov = (X^T X)^-1 X^T Omega X (X^T X)^-1,
Omega_ts = s_F^2 rho(t - s) (exact for the thinned series).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, stats

from protocols.errors import DesignError
from protocols.schedule import Schedule, ramp_and_hold

from ..exact import ExactReference
from ..inference import power
from ..noise import MIN_FORCE_RMS, NoiseModel
from ..robust import _adjustments, _sym_power, bm_df
from ..stiffness import CURL_CONTRASTS, Stiffness
from ..text import ONE_COORDINATE

__all__ = ["NoiseModel", "MIN_FORCE_RMS", "StaticDesign", "predict_static", "power", "min_detectable_ratio", "repetitions_needed",
           "optimal_directions", "predict_dynamic", "compare_protocols", "default_candidates", "wald_power",
           "htz_df", "dynamic_power", "check_stiffness"]

_C = np.array([0.0, -1.0, 1.0, 0.0])  # the plane's curl Kyx - Kxy on vec K (CURL_CONTRASTS[2][0])


def check_stiffness(K: ArrayLike, what: str = "K") -> NDArray[np.float64]:
    """K as a finite d x d array, d = 1 (a joint), 2 (the plane) or 3 (space); else a `DesignError`."""
    try:
        k = np.asarray(K, dtype=float)
    except (TypeError, ValueError):
        raise DesignError(f"{what} must be a finite 1x1, 2x2 or 3x3 matrix") from None
    if k.ndim == 0:
        k = k.reshape(1, 1)
    if k.ndim != 2 or k.shape[0] != k.shape[1] or k.shape[0] not in (1, 2, 3):
        raise DesignError(f"{what} must be a finite 1x1, 2x2 or 3x3 matrix (a joint, the plane, space), but got "
                          f"an array of shape {k.shape}")
    if not np.all(np.isfinite(k)):
        raise DesignError(f"{what} must be a finite 1x1, 2x2 or 3x3 matrix, but it has non-finite entries")
    return k


def wald_power(curl: ArrayLike, cov: ArrayLike, df: float, alpha: float = 0.05) -> float:
    """Power of the joint F(q, df) test of curl = 0 (q components) when the true curl is `curl` and the estimate's
    covariance `cov`: P(F'(q, df; lambda) > F_q,df(1 - alpha)), lambda = curl^T cov^-1 curl (df = inf: chi2_q)."""
    curl = np.atleast_1d(np.asarray(curl, dtype=float))
    q = curl.size
    lam = float(curl @ np.linalg.pinv(np.atleast_2d(np.asarray(cov, dtype=float))) @ curl)
    if not np.isfinite(df) or df > 1e6:
        return float(stats.ncx2.sf(stats.chi2.ppf(1 - alpha, q), q, lam)) if lam > 0 else float(alpha)
    crit = stats.f.ppf(1 - alpha, q, df)
    return float(stats.ncf.sf(crit, q, df, lam)) if lam > 0 else float(alpha)


def htz_df(d: NDArray, c: NDArray, omegas: NDArray, contrasts: NDArray) -> tuple[float, NDArray[np.float64]]:
    """(eta, E V): the HTZ degrees of freedom of the CR2 covariance V of `contrasts @ vec K` (q rows) and V's
    expectation, for the epoch design `d` (n, dof) with C = (D^T D)^-1 and the true epoch covariances `omegas`
    (n, dof, dof), the CR2 adjustments made from them (as the estimator makes them from its working model).

    V_st = sum_i (a_s,i^T e_i)(a_t,i^T e_i), a_s,i = A_i^T u_s,i, is a quadratic form in the epoch errors; the
    n x n matrices P_st[i, k] = sum_j R_ij R_kj a_s,i^T Omega_j a_t,k give E V_st = tr P_st and, once normalised
    by W = (E V)^-1/2 (P~_st = sum_ab W_sa W_tb P_ab), Var(D_st) = tr(P~_st P~_st) + tr(P~_ss P~_tt).
    eta = q (q + 1) / sum_st Var(D_st); for q = 1 it is the Bell-McCaffrey df (`ident.robust.bm_df`).

    R = I - D C D^T is formed a block of rows at a time (diagonal plus rank d), so the memory stays at about
    a million numbers whatever the number of epochs.
    """
    d = np.asarray(d, dtype=float)
    omegas = np.asarray(omegas, dtype=float)
    n, dof = d.shape
    contrasts = np.atleast_2d(np.asarray(contrasts, dtype=float))
    q = contrasts.shape[0]
    g = d @ c  # R = I - g d^T
    om = omegas.reshape(n, dof * dof)
    rows = max(1, min(n, 2**20 // max(n * dof * dof, 1)))
    blocks = [(lo, min(n, lo + rows)) for lo in range(0, n, rows)]

    def r_rows(lo: int, hi: int) -> NDArray:
        rb = -g[lo:hi] @ d.T
        rb[np.arange(hi - lo), np.arange(lo, hi)] += 1.0
        return rb

    # the CR2 adjustments A_i = S (S M_i S)^-1/2 S, S = Omega_i^1/2, M_i = sum_j R_ij^2 Omega_j (`ident.robust`)
    m_i = np.concatenate([r_rows(lo, hi) ** 2 @ om for lo, hi in blocks]).reshape(n, dof, dof)
    root = _sym_power(omegas, 0.5)
    adj = root @ _sym_power(root @ m_i @ root, -0.5) @ root
    a = np.array([np.einsum("isr,is->ir", adj, g @ row.reshape(dof, dof).T) for row in contrasts])  # (q, n, dof)
    pairs = [(r, r2) for r in range(dof) for r2 in range(dof)]
    expected = np.zeros((q, q))
    gram = np.zeros((q * q, q * q))  # gram[(a, b), (e, f)] = sum_ik P_ab[i, k] P_ef[i, k] = tr(P_ab P_fe)
    for lo, hi in blocks:
        rb = r_rows(lo, hi)
        mb = {}
        for r, r2 in pairs:  # M_rr'[B, :] = R[B, :] diag(Omega_rr') R^T, R^T = I - d g^T
            if (r2, r) in mb:
                mb[r, r2] = mb[r2, r]
                continue
            rw = rb * omegas[:, r, r2]
            mb[r, r2] = rw - (rw @ d) @ g.T
        pb = np.zeros((q, q, hi - lo, n))
        for s_ in range(q):
            for t in range(q):
                for r, r2 in pairs:
                    pb[s_, t] += a[s_, lo:hi, r][:, None] * mb[r, r2] * a[t, :, r2][None, :]
        idx = np.arange(hi - lo)
        expected += pb[:, :, idx, lo + idx].sum(axis=-1)
        flat = pb.reshape(q * q, -1)
        gram += flat @ flat.T
    w = _sym_power(expected, -0.5)
    tr = gram.reshape(q, q, q, q).transpose(0, 1, 3, 2)  # tr[a, b, c, e] = tr(P_ab P_ce)
    var = (np.einsum("sa,tb,sc,te,abce->st", w, w, w, w, tr, optimize=True)
           + np.einsum("sa,sb,tc,te,abce->st", w, w, w, w, tr, optimize=True))
    total = float(var.sum())
    return (float(q * (q + 1) / total) if total > 0 else float(n - dof)), expected


def _window_sums(rho, times_a: NDArray, times_b: NDArray) -> float:
    """sum_{j in A, k in B} rho(t_j - t_k) for evenly spaced windows, via the distribution of lags."""
    dt = times_a[1] - times_a[0] if times_a.size > 1 else 1.0
    na, nb = times_a.size, times_b.size
    offset = int(round((times_a[0] - times_b[0]) / dt))
    lags = np.arange(-(nb - 1), na)  # j - k in samples, with j, k counted from each window's start
    counts = np.minimum(np.minimum(lags + nb, na - lags), min(na, nb)).clip(min=0)
    return float(np.sum(counts * rho((lags + offset) * dt)))


@dataclass(frozen=True, eq=False)
class StaticDesign:
    """Predicted precision of the static estimate under a schedule and noise model, in d = 1, 2 or 3 coordinates.

    `cov` is Cov(vec K) (d^2 x d^2) and `sigma` the mean epoch residual covariance (d x d). The curl's fields
    follow the fit's: in the plane `curl_se` and `curl_df` are numbers (the t test's SE and Bell-McCaffrey df);
    in space `curl_se` is the three components' SEs, `curl_cov` their 3 x 3 covariance and `curl_df` the joint
    F(3, df) test's denominator df (HTZ, eta - 2; floored at 1, where eta < 3: with so few epochs, 6 along the
    axes say, the test has next to no power); for one coordinate they are None (no curl).
    """

    cov: NDArray[np.float64]
    sigma: NDArray[np.float64]
    curl_se: Any
    curl_df: Any
    n_epochs: int
    K: NDArray[np.float64]
    protocol: dict[str, Any] = field(default_factory=dict)
    reported_se: Any = None  # sqrt(E V) of the estimator's robust curl variance (default: curl_se)
    variance_df: float | None = None  # df of V's scaled chi-square under the true Omega (default: curl_df)
    reference: ExactReference | None = None  # the estimator's exact CR2 reference of the curl, under the true Omega
    curl_cov: NDArray[np.float64] | None = None  # space: the curl components' covariance (3 x 3); plane: 1 x 1

    @property
    def dof(self) -> int:
        """d: the number of coordinates (K is d x d)."""
        return int(np.shape(self.K)[0])

    @property
    def has_curl(self) -> bool:
        """False for one coordinate: a 1x1 K is its own spring-like part."""
        return self.dof > 1

    @property
    def K_se(self) -> NDArray[np.float64]:
        return np.sqrt(np.diag(self.cov)).reshape(self.dof, self.dof)

    def _need_curl(self) -> None:
        if not self.has_curl:
            raise DesignError(f"{ONE_COORDINATE}; the design of a 1x1 K is its standard error alone")

    def curl_for_ratio(self, ratio: float) -> float:
        """|curl| (N/m) of an antisymmetric part with ||Ka||/||Ks|| = ratio on this K's Ks (in space the
        length of the curl vector: ||Ka||_F = |curl| / sqrt(2) for d = 2 and 3 alike)."""
        self._need_curl()
        return float(np.sqrt(2.0) * ratio * np.linalg.norm(Stiffness(self.K).Ks))

    @property
    def least_favourable(self) -> NDArray[np.float64] | None:
        """Space: the unit curl direction of least power (the largest eigenvector of `curl_cov`); else None."""
        if self.dof != 3:
            return None
        _, v = np.linalg.eigh(self.curl_cov)
        u = v[:, -1]
        return u * np.sign(u[np.argmax(np.abs(u))])

    def power(self, ratio: float, alpha: float = 0.05, *, direction: ArrayLike | None = None) -> float:
        """Power of the estimator's curl test at this antisym_ratio, under the predicted Omega with the test's own
        exact reference (`ident.exact`) when the design has it, else the noncentral-t approximation `power`.
        In space: the joint F(3, df) test's power (noncentral F, module docstring) for a curl of this ratio along
        `direction` (default the least favourable one). One coordinate: a `DesignError` (no curl)."""
        size = self.curl_for_ratio(ratio)
        if self.dof == 3:
            u = self.least_favourable if direction is None else np.asarray(direction, dtype=float)
            if u.shape != (3,) or not np.linalg.norm(u) > 0:
                raise DesignError(f"a curl direction in space is a non-zero 3-vector, but got {direction!r}")
            return self.power_at(size * u / np.linalg.norm(u), alpha)
        return self.power_at(size, alpha)

    def power_at(self, curl, alpha: float = 0.05) -> float:
        """Power of the estimator's curl test when the true curl is `curl` (N/m): a number in the plane, the curl
        vector in space (a number there is its length along the least favourable direction)."""
        self._need_curl()
        if self.dof == 3:
            c = np.asarray(curl, dtype=float)
            if c.ndim == 0:
                c = float(c) * self.least_favourable
            return wald_power(c, self.curl_cov, self.curl_df, alpha)
        if self.reference is not None:
            return self.reference.power(0, curl, alpha)
        return power(curl, self.curl_se, self.curl_df, alpha, reported_se=self.reported_se,
                     variance_df=self.variance_df)

    def to_dict(self) -> dict[str, Any]:
        def plain(v):
            return np.asarray(v).tolist() if isinstance(v, np.ndarray) else v

        out = {"n_epochs": self.n_epochs, "dof": self.dof, "K_se": self.K_se.tolist(), "curl_se": plain(self.curl_se),
               "reported_se": plain(self.reported_se), "curl_df": self.curl_df, "variance_df": self.variance_df,
               "power_reference": ("exact" if self.reference is not None else "noncentral t") if self.dof == 2 else
               ("noncentral F (HTZ)" if self.dof == 3 else None),
               "protocol": self.protocol}
        if self.dof == 3:
            out["curl_cov"] = self.curl_cov.tolist()
        return out


def _epoch_design(schedule: Schedule, baseline_window: float, hold_fraction: float):
    d, windows = [], []
    t = schedule.t
    for e in schedule.epochs:  # index ranges by bisection (t is sorted): boolean masks made this O(epochs x samples)
        hold = slice(int(np.searchsorted(t, e.hold_end - hold_fraction * e.hold_duration - 1e-9, side="left")),
                     int(np.searchsorted(t, e.hold_end + 1e-9, side="right")))
        base = slice(*np.searchsorted(t, [e.onset - baseline_window - 1e-9, e.onset - 1e-9], side="left"))
        if hold.stop - hold.start < 2 or base.stop - base.start < 2:
            raise DesignError(f"epoch {e.index} lacks a hold window or a {baseline_window:g} s baseline window")
        d.append(schedule.displacement[hold].mean(axis=0) - schedule.displacement[base].mean(axis=0))
        windows.append((schedule.t[hold], schedule.t[base]))
    return np.array(d), windows


def predict_static(schedule: Schedule, K: ArrayLike, noise: NoiseModel = NoiseModel(), *,
                   baseline_window: float = 0.2, hold_fraction: float = 0.5) -> StaticDesign:
    """Predicted covariance of the static K estimate, the curl's standard error and its degrees of freedom,
    for a schedule and K of d = 1, 2 or 3 coordinates (the schedule's `dof` must be K's)."""
    K = check_stiffness(K)
    dof = K.shape[0]
    if schedule.dof != dof:
        raise DesignError(f"K is {dof}x{dof} but the schedule moves {schedule.dof} coordinate(s): give a "
                          f"{schedule.dof}x{schedule.dof} K or a schedule of {dof}")
    d, windows = _epoch_design(schedule, baseline_window, hold_fraction)
    n = d.shape[0]
    if n < dof + 1:
        raise DesignError(f"{n} epochs: the static fit needs at least {dof + 1}")
    sv = np.linalg.svd(d, compute_uv=False)
    if not sv[0] > 0 or sv[-1] * 1e3 <= sv[0]:
        raise DesignError({1: "all epoch displacements are zero", 2: "all epoch displacements lie on one line",
                           3: "all epoch displacements lie in one plane (or on one line)"}[dof]
                          + ": K cannot be identified")
    c = np.linalg.inv(d.T @ d)
    meat = np.zeros((dof * dof, dof * dof))
    sigma_mean = np.zeros((dof, dof))
    omegas = []
    for di, (th, tb) in zip(d, windows):
        nh, nb = th.size, tb.size
        v = noise.force_rms**2 * (_window_sums(noise.rho, th, th) / nh**2 + _window_sums(noise.rho, tb, tb) / nb**2
                                  - 2 * _window_sums(noise.rho, th, tb) / (nh * nb))
        vd = noise.position_rms**2 * (1.0 / nh + 1.0 / nb)
        kd = K @ di
        omega = v * np.eye(dof) + vd * K @ K.T + noise.stiffness_cv**2 * np.outer(kd, kd)
        sigma_mean += omega / n
        meat += np.kron(omega, np.outer(di, di))
        omegas.append(omega)
    bread = np.kron(np.eye(dof), c)
    cov = bread @ meat @ bread
    omegas = np.array(omegas)
    common = dict(cov=cov, sigma=sigma_mean, n_epochs=n, K=K, protocol=dict(schedule.options))
    if dof == 1:
        return StaticDesign(curl_se=None, curl_df=None, **common)
    if dof == 3:
        contrasts = CURL_CONTRASTS[3]
        curl_cov = contrasts @ cov @ contrasts.T
        eta, expected = htz_df(d, c, omegas, contrasts)
        q = contrasts.shape[0]
        return StaticDesign(curl_se=np.sqrt(np.diag(curl_cov)), curl_df=max(eta - q + 1.0, 1.0), curl_cov=curl_cov,
                            reported_se=np.sqrt(np.clip(np.diag(expected), 0.0, None)), variance_df=eta, **common)
    curl_se = float(np.sqrt(_C @ cov @ _C))
    # the estimator's CR2 adjustments, made with its working model (here the true one, which REML estimates)
    resid_maker, adj = _adjustments(d, c, omegas)
    leaked = np.einsum("ij,jrs->irs", resid_maker**2, omegas)  # E[e^_i e^_i^T]
    a = np.einsum("isr,is->ir", adj, d @ c @ _C.reshape(2, 2).T)
    reported = float(np.sqrt(np.einsum("ir,irs,is->", a, leaked, a)))
    df_est = df_v = bm_df(d, _C, omegas)
    return StaticDesign(curl_se=curl_se, curl_df=df_est, reported_se=reported, variance_df=df_v,
                        reference=ExactReference(d, _C, omegas), curl_cov=np.array([[curl_se**2]]), **common)


def _smallest_ratio(f) -> float:
    """Smallest r >= 0 with f(r) >= 0, for f(r) = power(r) - target increasing in r (inf beyond r = 1000)."""
    if f(0.0) >= 0:
        return 0.0
    hi = 1e-3
    while f(hi) < 0:
        hi *= 2
        if hi > 1e3:
            return float("inf")
    return float(optimize.brentq(f, 0.0, hi, xtol=1e-6))


def _check_target(alpha: float, target: float) -> None:
    if not 0 < alpha < target < 1:
        raise DesignError(f"the wanted power ({target:g}) must lie between the test's level ({alpha:g}) and 1: "
                          "a test detects no effect with probability alpha")


def min_detectable_ratio(design: StaticDesign, *, alpha: float = 0.05, target: float = 0.8) -> float:
    """Smallest antisym_ratio detected with probability `target` at level `alpha`."""
    _check_target(alpha, target)
    return _smallest_ratio(lambda r: design.power(r, alpha) - target)


def repetitions_needed(make_schedule, K: ArrayLike, noise: NoiseModel, *, ratio: float, alpha: float = 0.05,
                       target: float = 0.9, max_repetitions: int = 200) -> int | None:
    """Smallest number of repetitions r <= `max_repetitions` for which `make_schedule(r)` detects `ratio`
    with power `target` (None if none does).

    Power grows with r, so r is found by doubling and then bisection: at most about 2 log2(max) predictions,
    where a linear search made up to `max_repetitions` of them (over 10 minutes at ratio 1e-7).
    """
    if check_stiffness(K).shape[0] == 1:
        raise DesignError(f"{ONE_COORDINATE}: no power to reach, so no number of repetitions to find")

    def enough(r: int) -> bool:
        try:
            return predict_static(make_schedule(r), K, noise).power(ratio, alpha) >= target
        except DesignError:
            return False

    hi = 1
    while not enough(hi):
        if hi >= max_repetitions:
            return None
        hi = min(2 * hi, max_repetitions)
    lo = hi // 2  # enough(lo) is False (or lo == 0)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if enough(mid) else (mid, hi)
    return hi


def _curl_var_and_logdet(angles: NDArray, sigma: NDArray) -> tuple[float, float]:
    u = np.column_stack([np.cos(angles), np.sin(angles)])
    return _criteria(u.T @ u, sigma)


def _criteria(m: NDArray, sigma: NDArray) -> tuple[float, float]:
    """(variance of the curl Kyx - Kxy per unit noise, log det D^T D) of a design with moment matrix m = D^T D."""
    det = float(np.linalg.det(m))
    if det <= 1e-12:
        return float("inf"), -float("inf")
    c = np.linalg.inv(m)
    return float(_C @ np.kron(sigma, c) @ _C), float(np.log(det))


def _moments(z: NDArray, n: int) -> NDArray:
    """D^T D of n unit steps whose mean of (cos 2a, sin 2a) is z (|z| <= 1)."""
    return 0.5 * n * np.array([[1.0 + z[0], z[1]], [z[1], 1.0 - z[0]]])


def _directions_with(z: NDArray, n: int) -> NDArray:
    """n directions (rad) whose mean of (cos 2a, sin 2a) is z: 2a spread evenly over an arc of half-width delta
    about arg z, delta chosen so that the mean has length |z| (delta = pi spreads them over the whole circle,
    mean 0, the evenly spaced half-circle)."""
    r, phi = float(np.hypot(*z)), float(np.arctan2(z[1], z[0]))
    s = -1.0 + (2.0 * np.arange(n) + 1.0) / n  # midpoints of n equal parts of [-1, 1]
    if n == 1 or r >= 1.0 - 1e-12:
        delta = 0.0
    elif r <= 1e-12:
        delta = np.pi
    else:  # the mean length (1/n) sum cos(delta s_k) falls from 1 at delta = 0 to 0 at delta = pi
        delta = optimize.brentq(lambda d: np.mean(np.cos(d * s)) - r, 0.0, np.pi, xtol=1e-13)
    return 0.5 * (phi + delta * s)


def optimal_directions(n_epochs: int, *, criterion: str = "D", sigma: ArrayLike = np.eye(2), seed: int = 0,
                       starts: int = 20) -> NDArray[np.float64]:
    """Directions (deg, in [0, 180)) of `n_epochs` equal-amplitude steps, optimal for K ('D': maximum
    det D^T D) or for the curl ('curl': minimum variance of Kyx - Kxy under residual covariance `sigma`).

    Both criteria depend on the directions a_k only through D^T D = (n/2) [[1 + z1, z2], [z2, 1 - z1]],
    z = mean of (cos 2a_k, sin 2a_k), which any z in the unit disk gives. So the optimum is searched over z
    (two numbers, `starts` Nelder-Mead starts drawn with `seed`), whatever the number of epochs, and
    directions with that z are returned (`_directions_with`; a step along a and one along a + 180 deg are the
    same for both criteria). D-optimal is z = 0: evenly spaced over 180 deg.
    """
    if n_epochs < 2:
        raise DesignError("at least 2 epochs are needed to identify K")
    sigma = np.asarray(sigma, dtype=float)
    if criterion not in ("D", "curl"):
        raise DesignError(f"invalid value for the 'criterion' parameter: expected 'D' or 'curl', but got {criterion!r}")
    if criterion == "D":
        return np.sort(np.degrees(_directions_with(np.zeros(2), n_epochs)) % 180.0)

    def inside(w: NDArray) -> NDArray:  # the open unit disk, smoothly: |z| = tanh|w|
        r = np.hypot(*w)
        return w if r == 0 else w * (np.tanh(r) / r)

    def objective(w: NDArray) -> float:
        return _criteria(_moments(inside(w), n_epochs), sigma)[0]

    rng = np.random.default_rng(seed)
    best, best_val = np.zeros(2), objective(np.zeros(2))
    for _ in range(starts):
        res = optimize.minimize(objective, rng.normal(0.0, 1.0, 2), method="Nelder-Mead",
                                options={"xatol": 1e-9, "fatol": 1e-14, "maxiter": 2000})
        if res.fun < best_val:
            best, best_val = res.x, res.fun
    return np.sort(np.degrees(_directions_with(inside(best), n_epochs)) % 180.0)


def predict_dynamic(schedule: Schedule, K: ArrayLike, B: ArrayLike, M: ArrayLike, noise: NoiseModel = NoiseModel(),
                    *, cutoff: float = 30.0) -> dict[str, Any]:
    """Predicted standard errors of the dynamic estimate's K, B and M ({'K_se': (d, d), ...}) for a schedule of
    d = 1, 2 or 3 coordinates, and the curl's: 'curl_se' a number in the plane, the three components' SEs in
    space (with their covariance 'curl_cov'), None for one coordinate. (K, B and M do not enter: the SEs depend
    on the schedule and the noise; K only fixes d.)"""
    from ..kinematics import filtered_kinematics

    dof = schedule.dof
    if check_stiffness(K).shape[0] != dof:
        raise DesignError(f"K is {np.shape(K)[0]}x{np.shape(K)[0]} but the schedule moves {dof} coordinate(s)")
    t = schedule.t
    rate = schedule.rate
    trim = int(np.ceil(3.0 / cutoff * rate))
    step = max(1, int(rate // (5.0 * cutoff)))
    idx = np.arange(trim, t.size - trim, step)
    xf, v, a, _ = filtered_kinematics(t, schedule.displacement, np.zeros_like(schedule.displacement), cutoff=cutoff,
                                      at=idx)
    x = np.column_stack([np.ones(idx.size), xf - xf.mean(axis=0), v, a])
    xtx_inv = np.linalg.inv(x.T @ x)
    dt = step / rate
    # correlation of the force noise after the estimator's low-pass: white noise becomes band-limited at the
    # cutoff (sinc); coloured noise slower than the cutoff keeps its own exponential correlation
    if noise.force_bandwidth is None:
        var, rho = noise.force_rms**2 * 2 * cutoff / rate, lambda lag: np.sinc(2 * cutoff * lag)
    else:
        eff = NoiseModel(force_rms=noise.force_rms, force_bandwidth=min(noise.force_bandwidth, cutoff))
        var, rho = noise.force_rms**2, eff.rho
    meat = x.T @ x * rho(0.0)
    for lag in range(1, min(idx.size - 1, 400)):
        r = float(rho(lag * dt))
        if abs(r) < 1e-4 and lag > 20:
            break
        cross = x[lag:].T @ x[:-lag]
        meat += r * (cross + cross.T)
    cov = var * xtx_inv @ meat @ xtx_inv
    se = np.sqrt(np.diag(cov))
    # every force row shares the design and has independent, equal noise: Cov(vec K) = I (x) S, S the K
    # columns' block, so K_ij's SE is its column's, and the curl's covariance is C (I (x) S) C^T
    k_cols = slice(1, 1 + dof)
    out = {"K_se": np.tile(se[k_cols], (dof, 1)), "B_se": np.tile(se[1 + dof:1 + 2 * dof], (dof, 1)),
           "M_se": np.tile(se[1 + 2 * dof:1 + 3 * dof], (dof, 1))}
    if dof == 1:
        return {**out, "curl_se": None}
    if dof == 2:
        return {**out, "curl_se": float(np.hypot(se[1], se[2]))}
    contrasts = CURL_CONTRASTS[3]
    curl_cov = contrasts @ np.kron(np.eye(dof), cov[k_cols, k_cols]) @ contrasts.T
    return {**out, "curl_se": np.sqrt(np.diag(curl_cov)), "curl_cov": curl_cov}


def dynamic_power(pred: dict[str, Any], K: ArrayLike, ratio: float, alpha: float = 0.05) -> float | None:
    """Power of the dynamic fit's curl test (its df are in the thousands: 10 000 stand for them) at this
    antisym_ratio, from `predict_dynamic`'s SEs: the t test in the plane, the F(3, df) test in space along the
    least favourable direction; None for one coordinate."""
    if pred.get("curl_se") is None:
        return None
    size = float(np.sqrt(2.0) * ratio * np.linalg.norm(Stiffness(check_stiffness(K)).Ks))
    if "curl_cov" in pred:
        _, v = np.linalg.eigh(pred["curl_cov"])
        return wald_power(size * v[:, -1], pred["curl_cov"], _BIG_DF, alpha)
    return power(size, pred["curl_se"], _BIG_DF, alpha)


_BIG_DF = 10_000.0  # the dynamic fit's degrees of freedom are in the thousands: a normal reference


def compare_protocols(schedules: dict[str, Schedule], K: ArrayLike, noise: NoiseModel, *, ratio: float,
                      alpha: float = 0.05, target: float = 0.9, B: ArrayLike | None = None,
                      M: ArrayLike | None = None) -> list[dict[str, Any]]:
    """One row per named schedule: epochs, duration, predicted SEs, power at `ratio`, and the minimum
    detectable ratio at `target` power. Ramp-and-hold schedules get the static prediction; stochastic and
    multisine ones (one long epoch) the dynamic one, with `B` and `M` (default the demo arm's).

    K may be 1x1, 2x2 or 3x3 (each schedule of as many coordinates). In space 'curl_se' is the components' SEs
    and the power the joint F(3, df) test's in the least favourable direction; for one coordinate 'curl_se',
    'power' and 'min_detectable_ratio' are None (there is no curl) and 'note' says so."""
    _check_target(alpha, target)
    K = check_stiffness(K)
    rows = []
    for name, sched in schedules.items():
        if sched.options.get("protocol") in ("stochastic", "multisine"):
            rows.append(_dynamic_row(name, sched, K, noise, ratio, alpha, target, B, M))
            continue
        des = predict_static(sched, K, noise)
        row = {"protocol": name, "n_epochs": des.n_epochs, "duration_s": sched.duration,
               "K_se_mean": float(des.K_se.mean())}
        if not des.has_curl:
            rows.append({**row, "curl_se": None, "curl_df": None, "power": None, "min_detectable_ratio": None,
                         "note": ONE_COORDINATE})
            continue
        rows.append({**row, "curl_se": des.curl_se.tolist() if des.dof == 3 else des.curl_se, "curl_df": des.curl_df,
                     "power": des.power(ratio, alpha),
                     "min_detectable_ratio": min_detectable_ratio(des, alpha=alpha, target=target)})
    return rows


def _dynamic_row(name, sched, K, noise, ratio, alpha, target, B, M) -> dict[str, Any]:
    if K.shape[0] == 2 and (B is None or M is None):  # the default arm's, linearised at (45, 90) deg
        from synthetic.chain import DEFAULT_JOINT_VISCOSITY, PlanarChain
        from synthetic.joint_space import joint_to_endpoint_stiffness

        chain, q = PlanarChain.two_link_arm(), np.radians([45.0, 90.0])
        m_arm = np.linalg.inv(chain.endpoint_mobility(q))
        B = joint_to_endpoint_stiffness(DEFAULT_JOINT_VISCOSITY, q, chain) if B is None else B
        M = (m_arm + m_arm.T) / 2 if M is None else M
    pred = predict_dynamic(sched, K, B, M, noise)  # (B and M do not enter the SEs)
    row = {"protocol": name, "n_epochs": len(sched.epochs), "duration_s": sched.duration,
           "K_se_mean": float(pred["K_se"].mean())}
    if pred["curl_se"] is None:
        return {**row, "curl_se": None, "curl_df": None, "power": None, "min_detectable_ratio": None,
                "estimate": "dynamic", "note": ONE_COORDINATE}
    f = lambda r: dynamic_power(pred, K, r, alpha) - target  # noqa: E731
    curl_se = pred["curl_se"]
    return {**row, "curl_se": curl_se.tolist() if isinstance(curl_se, np.ndarray) else curl_se,
            "curl_df": _BIG_DF,
            "power": dynamic_power(pred, K, ratio, alpha),
            "min_detectable_ratio": _smallest_ratio(f),
            "estimate": "dynamic"}


def default_candidates(amplitude: float | None = None, repetitions: int = 5, hold: float = 0.5, *,
                       dof: int = 2) -> dict[str, Schedule]:
    """The candidate protocols `springlike design` compares when none is given, in `dof` coordinates: in the plane
    4, 8 and 16 directions (default amplitude 8 mm); in space the 6 axis and 8 diagonal directions and 12 and 20
    evenly spread ones (8 mm); for a joint + and - steps (0.03 rad); each with half the amplitude, twice the
    repetitions and half the hold, and stochastic perturbations of 2 mm (0.01 rad) RMS."""
    from protocols.stochastic import stochastic

    if dof not in (1, 2, 3):
        raise DesignError(f"invalid value for the 'dof' parameter: expected 1, 2 or 3, but got {dof!r}")
    amplitude = (0.03 if dof == 1 else 0.008) if amplitude is None else amplitude
    size = lambda a: f"{a:g} rad" if dof == 1 else f"{1e3 * a:g} mm"  # noqa: E731
    ramp = lambda dirs, a=amplitude, r=repetitions, h=hold: ramp_and_hold(  # noqa: E731
        dirs, a, repetitions=r, hold=h, seed=0, dof=dof)
    out = {}
    if dof == 2:
        for n in (4, 8, 16):
            out[f"{n} directions x {repetitions} reps, {size(amplitude)}"] = ramp(n)
        base, base_name = 8, "8 directions"
    elif dof == 3:
        for dirs, label in (("axes", "6 axes"), ("diagonals", "8 diagonals"), (12, "12 directions"),
                            (20, "20 directions")):
            out[f"{label} x {repetitions} reps, {size(amplitude)}"] = ramp(dirs)
        base, base_name = "axes", "6 axes"
    else:
        base, base_name = 2, "+/- steps"
        out[f"{base_name} x {repetitions} reps, {size(amplitude)}"] = ramp(base)
    out[f"{base_name} x {repetitions} reps, {size(amplitude / 2)}"] = ramp(base, amplitude / 2)
    out[f"{base_name} x {2 * repetitions} reps, {size(amplitude)}"] = ramp(base, r=2 * repetitions)
    out[f"{base_name} x {repetitions} reps, {size(amplitude)}, hold {hold / 2:g} s"] = ramp(base, h=hold / 2)
    rms = 0.01 if dof == 1 else 0.002
    for bw in (5.0, 10.0):
        out[f"stochastic {size(rms)} RMS, {bw:g} Hz, 45 s"] = stochastic(rms, bw, 45.0, seed=0, dof=dof)
    return out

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
from scipy import optimize

from protocols.errors import DesignError
from protocols.schedule import Schedule, ramp_and_hold

from ..exact import ExactReference
from ..inference import power
from ..noise import MIN_FORCE_RMS, NoiseModel
from ..robust import _adjustments, bm_df
from ..stiffness import Stiffness

__all__ = ["NoiseModel", "MIN_FORCE_RMS", "StaticDesign", "predict_static", "power", "min_detectable_ratio", "repetitions_needed",
           "optimal_directions", "predict_dynamic", "compare_protocols", "default_candidates"]

_C = np.array([0.0, -1.0, 1.0, 0.0])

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
    """Predicted precision of the static estimate under a schedule and noise model."""

    cov: NDArray[np.float64]
    sigma: NDArray[np.float64]
    curl_se: float
    curl_df: float
    n_epochs: int
    K: NDArray[np.float64]
    protocol: dict[str, Any] = field(default_factory=dict)
    reported_se: float | None = None  # sqrt(E V) of the estimator's robust curl variance (default: curl_se)
    variance_df: float | None = None  # df of V's scaled chi-square under the true Omega (default: curl_df)
    reference: ExactReference | None = None  # the estimator's exact CR2 reference of the curl, under the true Omega

    @property
    def K_se(self) -> NDArray[np.float64]:
        return np.sqrt(np.diag(self.cov)).reshape(2, 2)

    def curl_for_ratio(self, ratio: float) -> float:
        """|curl| (N/m) of an antisymmetric part with ||Ka||/||Ks|| = ratio on this K's Ks."""
        return float(np.sqrt(2.0) * ratio * np.linalg.norm(Stiffness(self.K).Ks))

    def power(self, ratio: float, alpha: float = 0.05) -> float:
        """Power of the estimator's curl test at this antisym_ratio, under the predicted Omega with the test's own
        exact reference (`ident.exact`) when the design has it, else the noncentral-t approximation `power`."""
        return self.power_at(self.curl_for_ratio(ratio), alpha)

    def power_at(self, curl: float, alpha: float = 0.05) -> float:
        """Power of the estimator's curl test when the true curl is `curl` (N/m)."""
        if self.reference is not None:
            return self.reference.power(0, curl, alpha)
        return power(curl, self.curl_se, self.curl_df, alpha, reported_se=self.reported_se,
                     variance_df=self.variance_df)

    def to_dict(self) -> dict[str, Any]:
        return {"n_epochs": self.n_epochs, "K_se": self.K_se.tolist(), "curl_se": self.curl_se,
                "reported_se": self.reported_se, "curl_df": self.curl_df, "variance_df": self.variance_df,
                "power_reference": "exact" if self.reference is not None else "noncentral t",
                "protocol": self.protocol}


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
    """Predicted covariance of the static K estimate, the curl's standard error and its degrees of freedom."""
    K = np.asarray(K, dtype=float)
    d, windows = _epoch_design(schedule, baseline_window, hold_fraction)
    n = d.shape[0]
    if n < 3:
        raise DesignError(f"{n} epochs: the static fit needs at least 3")
    sv = np.linalg.svd(d, compute_uv=False)
    if sv[1] * 1e3 <= sv[0]:
        raise DesignError("all epoch displacements lie on one line: K cannot be identified")
    c = np.linalg.inv(d.T @ d)
    meat = np.zeros((4, 4))
    sigma_mean = np.zeros((2, 2))
    omegas = []
    for di, (th, tb) in zip(d, windows):
        nh, nb = th.size, tb.size
        v = noise.force_rms**2 * (_window_sums(noise.rho, th, th) / nh**2 + _window_sums(noise.rho, tb, tb) / nb**2
                                  - 2 * _window_sums(noise.rho, th, tb) / (nh * nb))
        vd = noise.position_rms**2 * (1.0 / nh + 1.0 / nb)
        kd = K @ di
        omega = v * np.eye(2) + vd * K @ K.T + noise.stiffness_cv**2 * np.outer(kd, kd)
        sigma_mean += omega / n
        meat += np.kron(omega, np.outer(di, di))
        omegas.append(omega)
    bread = np.kron(np.eye(2), c)
    cov = bread @ meat @ bread
    curl_se = float(np.sqrt(_C @ cov @ _C))
    omegas = np.array(omegas)
    # the estimator's CR2 adjustments, made with its working model (here the true one, which REML estimates)
    resid_maker, adj = _adjustments(d, c, omegas)
    leaked = np.einsum("ij,jrs->irs", resid_maker**2, omegas)  # E[e^_i e^_i^T]
    a = np.einsum("isr,is->ir", adj, d @ c @ _C.reshape(2, 2).T)
    reported = float(np.sqrt(np.einsum("ir,irs,is->", a, leaked, a)))
    df_est = df_v = bm_df(d, _C, omegas)
    return StaticDesign(cov=cov, sigma=sigma_mean, curl_se=curl_se, curl_df=df_est, n_epochs=n, K=K,
                        protocol=dict(schedule.options), reported_se=reported, variance_df=df_v,
                        reference=ExactReference(d, _C, omegas))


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
                    *, cutoff: float = 30.0) -> dict[str, NDArray[np.float64]]:
    """Predicted standard errors of the dynamic estimate's K, B and M ({'K_se': (2, 2), ...})."""
    from ..kinematics import filtered_kinematics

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
    # both force rows share the design and independent, equal noise: Kyx (row y, d_x) and Kxy (row x, d_y)
    return {"K_se": np.tile(se[1:3], (2, 1)), "B_se": np.tile(se[3:5], (2, 1)), "M_se": np.tile(se[5:7], (2, 1)),
            "curl_se": float(np.hypot(se[1], se[2]))}


def compare_protocols(schedules: dict[str, Schedule], K: ArrayLike, noise: NoiseModel, *, ratio: float,
                      alpha: float = 0.05, target: float = 0.9, B: ArrayLike | None = None,
                      M: ArrayLike | None = None) -> list[dict[str, Any]]:
    """One row per named schedule: epochs, duration, predicted SEs, power at `ratio`, and the minimum
    detectable ratio at `target` power. Ramp-and-hold schedules get the static prediction; stochastic and
    multisine ones (one long epoch) the dynamic one, with `B` and `M` (default the demo arm's)."""
    _check_target(alpha, target)
    rows = []
    for name, sched in schedules.items():
        if sched.options.get("protocol") in ("stochastic", "multisine"):
            rows.append(_dynamic_row(name, sched, K, noise, ratio, alpha, target, B, M))
            continue
        des = predict_static(sched, K, noise)
        rows.append({"protocol": name, "n_epochs": des.n_epochs, "duration_s": sched.duration,
                     "K_se_mean": float(des.K_se.mean()), "curl_se": des.curl_se, "curl_df": des.curl_df,
                     "power": des.power(ratio, alpha),
                     "min_detectable_ratio": min_detectable_ratio(des, alpha=alpha, target=target)})
    return rows


def _dynamic_row(name, sched, K, noise, ratio, alpha, target, B, M) -> dict[str, Any]:
    if B is None or M is None:  # the default arm's, linearised at (45, 90) deg
        from synthetic.chain import DEFAULT_JOINT_VISCOSITY, PlanarChain
        from synthetic.joint_space import joint_to_endpoint_stiffness

        chain, q = PlanarChain.two_link_arm(), np.radians([45.0, 90.0])
        m_arm = np.linalg.inv(chain.endpoint_mobility(q))
        B = joint_to_endpoint_stiffness(DEFAULT_JOINT_VISCOSITY, q, chain) if B is None else B
        M = (m_arm + m_arm.T) / 2 if M is None else M
    pred = predict_dynamic(sched, K, B, M, noise)
    delta = float(np.sqrt(2.0) * ratio * np.linalg.norm(Stiffness(K).Ks))
    big = 10_000.0  # the dynamic fit's degrees of freedom are in the thousands: a normal reference
    f = lambda r: power(np.sqrt(2.0) * r * np.linalg.norm(Stiffness(K).Ks), pred["curl_se"], big, alpha) - target  # noqa: E731
    return {"protocol": name, "n_epochs": len(sched.epochs), "duration_s": sched.duration,
            "K_se_mean": float(pred["K_se"].mean()), "curl_se": pred["curl_se"], "curl_df": big,
            "power": power(delta, pred["curl_se"], big, alpha),
            "min_detectable_ratio": _smallest_ratio(f),
            "estimate": "dynamic"}


def default_candidates(amplitude: float = 0.008, repetitions: int = 5, hold: float = 0.5) -> dict[str, Schedule]:
    """The candidate protocols `springlike design` compares when none is given."""
    out = {}
    for n in (4, 8, 16):
        out[f"{n} directions x {repetitions} reps, {1e3 * amplitude:g} mm"] = ramp_and_hold(
            n, amplitude, repetitions=repetitions, hold=hold, seed=0)
    out[f"8 directions x {repetitions} reps, {1e3 * amplitude / 2:g} mm"] = ramp_and_hold(
        8, amplitude / 2, repetitions=repetitions, hold=hold, seed=0)
    out[f"8 directions x {2 * repetitions} reps, {1e3 * amplitude:g} mm"] = ramp_and_hold(
        8, amplitude, repetitions=2 * repetitions, hold=hold, seed=0)
    out[f"8 directions x {repetitions} reps, {1e3 * amplitude:g} mm, hold {hold / 2:g} s"] = ramp_and_hold(
        8, amplitude, repetitions=repetitions, hold=hold / 2, seed=0)
    from protocols.stochastic import stochastic

    for bw in (5.0, 10.0):
        out[f"stochastic 2 mm RMS, {bw:g} Hz, 45 s"] = stochastic(0.002, bw, 45.0, seed=0)
    return out

"""Design for the cascade: the reflex stiffness's standard error under a stochastic protocol, and the
perturbation bandwidth that separates a 25-40 ms reflex from the intrinsic pathway.

The cascade is linear in its coefficients once the delay is fixed, so the estimates' spread does not depend
on the stiffness values: with the delay given it is predicted by fitting (`fit_cascade`, the delay given)
records of the protocol whose force is a nominal intrinsic response plus the noise model's force noise (and
encoder noise on the position), a few independent draws averaged. The reflex curl's power then follows from
its SE and df as for the other designs (`ident.design.power`), at the curl of the requested
``||Ka|| / ||Ks||``. Encoder noise makes the SEs depend on B and M (see `predict_cascade`).

When the fit will estimate the delay (its default), that no longer holds: how well the profile likelihood
pins the delay depends on the reflex itself, and at a wrong delay the reflex's SE grows or its estimate
shrinks (over 200 fits of a reflex with curl 138 N/m, the 14 % whose delay came out under 25 ms, against
30, had a mean curl of 59 N/m and a median SE 5 times the others'). With ``estimate_delay`` the records
carry the nominal reflex (`K_reflex`, `B_reflex`), each is fitted as the experiment will be, with the delay
estimated, and the power is the rejection rate of these simulated fits (a simulation-based power analysis;
its binomial SE is `power_se`). Averaging each fit's power given its reported SE instead predicted 0.90
where 0.82 was observed: it takes each estimate as centred on the truth, which the short-delay ones are not.
The prediction is for that reflex's own curl.

Measured (tests/benchmarks/bench_cascade_power.py, 10 s, 0.2 N force and 20 um encoder noise, a reflex of
40-60 N/m with no velocity gain, 200 fits): with the delay given, predicted power 0.899, observed 0.930
(predicted SE 11.92 N/m, Monte Carlo SD 11.18); with the delay estimated the same curl (38.6 N/m) is
detected 0.535 of the time, and ``estimate_delay`` (200 draws) predicts 0.545 +/- 0.035; at the curl where it
predicts 0.900 +/- 0.021 (175.8 N/m), 0.890 +/- 0.022 is observed.
"""

from __future__ import annotations

import warnings

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import signal

from protocols.errors import DataWarning, DesignError
from protocols.recording import Recording

from .cascade import fit_cascade
from ..inference import power
from ..noise import NoiseModel
from ..inference import t_test
from ..stiffness import Stiffness

__all__ = ["CascadeDesign", "predict_cascade", "bandwidth_table", "design_seconds", "DELAYS_S", "BANDWIDTHS_HZ",
           "SECONDS_PER_SAMPLE", "TABLE_FITS"]

#: The reflex delays the bandwidth table covers (s) and the bandwidths it tries (Hz).
DELAYS_S = (0.025, 0.030, 0.035, 0.040)
BANDWIDTHS_HZ = (5.0, 8.0, 10.0, 15.0, 20.0, 25.0)
#: The cost of one simulated record and its fit, s per sample (1 kHz), with the delay given and estimated;
#: measured on the CI machine size (2 cores): 2.8-3.4 and 20-22 us (10-60 s records), rounded up.
SECONDS_PER_SAMPLE = {"given": 4e-6, "estimated": 25e-6}
#: Simulated fits of `bandwidth_table` at its defaults: every bandwidth and delay, 2 draws each.
TABLE_FITS = len(BANDWIDTHS_HZ) * len(DELAYS_S) * 2
#: Samples of a stochastic protocol beyond its full-strength duration (baseline, tapers, rest), s.
_EXTRA_S = 3.0
_M = np.array([[1.5, 0.0], [0.0, 1.5]])  # a nominal endpoint mass, kg
_B = np.array([[5.0, 0.0], [0.0, 5.0]])  # and viscosity, N s/m


@dataclass(frozen=True)
class CascadeDesign:
    """Predicted SEs of the reflex and intrinsic K (N/m) and of the reflex curl, with the t df."""

    K_reflex_se: np.ndarray
    K_intrinsic_se: np.ndarray
    curl_se: float
    df: float
    separable: bool
    protocol: dict[str, Any]
    #: With the delay estimated: each simulated fit's (reflex curl estimate, its SE, df), and the nominal
    #: reflex's curl they were drawn at
    draws: tuple[tuple[float, float, float], ...] = ()
    nominal_curl: float | None = None

    @property
    def delay_estimated(self) -> bool:
        return bool(self.draws)

    def power(self, curl: float, alpha: float = 0.05) -> float:
        """Power of the reflex curl test at `curl`. With the delay estimated it is the simulated fits' rejection
        rate, which holds for the nominal reflex's curl only (the precision depends on the reflex)."""
        if not self.separable:
            return 0.0
        if not self.draws:
            return power(curl, self.curl_se, self.df, alpha)
        if not np.isclose(curl, self.nominal_curl, rtol=1e-6, atol=1e-9):
            raise DesignError(f"with the delay estimated the power is predicted for the nominal reflex's curl "
                              f"{self.nominal_curl:.4g} N/m only, not {curl:.4g}: the delay's precision depends on "
                              "the reflex, so give that reflex")
        return float(np.mean([t_test(c, se, df, alpha=alpha)[0] < alpha for c, se, df in self.draws]))

    def power_se(self, curl: float, alpha: float = 0.05) -> float:
        """The Monte Carlo (binomial) SE of `power` with the delay estimated; 0 with it given (no counting)."""
        if not self.draws:
            return 0.0
        p = self.power(curl, alpha)
        return float(np.sqrt(p * (1 - p) / len(self.draws)))

    def to_dict(self) -> dict[str, Any]:
        return {"K_reflex_se": self.K_reflex_se.tolist(), "K_intrinsic_se": self.K_intrinsic_se.tolist(),
                "reflex_curl_se": self.curl_se, "curl_df": self.df, "separable": self.separable,
                "delay_estimated": self.delay_estimated, "draws": len(self.draws), "nominal_curl": self.nominal_curl,
                "protocol": self.protocol}


def _record(K: np.ndarray, B: np.ndarray, M: np.ndarray, Kr: np.ndarray, Br: np.ndarray, delay: float,
            noise: NoiseModel, rms: float, bandwidth: float, duration: float, kind: str,
            rng: np.random.Generator, seed: int) -> Recording:
    from protocols.stochastic import stochastic

    s = stochastic(rms, bandwidth, duration, kind=kind, seed=seed)
    d = s.displacement
    v, a = s.derivatives()[:2]
    lag = int(round(delay * s.rate))
    late = lambda z: np.vstack([np.zeros((lag, 2)), z[:-lag]])  # noqa: E731
    e = rng.standard_normal(d.shape)
    if noise.force_bandwidth is not None:  # first-order low-pass, as NoiseModel.rho describes
        b, a_ = signal.butter(1, noise.force_bandwidth, fs=s.rate)
        e = signal.lfilter(b, a_, e, axis=0)
        e /= e.std(axis=0)
    force = -(d @ K.T + v @ B.T + a @ M.T + late(d) @ Kr.T + late(v) @ Br.T) + noise.force_rms * e
    hand = np.array([0.0, 0.45])
    return Recording(t=s.t, position=hand + d + rng.normal(0.0, noise.position_rms, d.shape), force=force,
                     commanded=hand + d, phase=s.phase)


def design_seconds(duration: float, draws: int, *, estimate_delay: bool, table: bool, rate: float = 1000.0) -> float:
    """Estimated time (s) of `predict_cascade` with `draws` simulated fits of `duration` s records, and of the
    bandwidth table (`table`: len(BANDWIDTHS_HZ) x len(DELAYS_S) x 2 more fits, the delay given)."""
    samples = (duration + _EXTRA_S) * rate
    cost = draws * samples * SECONDS_PER_SAMPLE["estimated" if estimate_delay else "given"]
    if table:
        cost += TABLE_FITS * samples * SECONDS_PER_SAMPLE["given"]
    return float(cost)


def predict_cascade(K: ArrayLike, noise: NoiseModel = NoiseModel(), *, B: ArrayLike | None = None,
                    M: ArrayLike | None = None, K_reflex: ArrayLike | None = None, B_reflex: ArrayLike | None = None,
                    rms: float = 0.003, bandwidth: float = 15.0, duration: float = 30.0, delay: float = 0.030,
                    kind: str = "gaussian", draws: int | None = None, seed: int = 0,
                    estimate_delay: bool = False, on_draw=None) -> CascadeDesign:
    """Predicted precision of `fit_cascade` on a stochastic protocol (see the module docstring).

    K (intrinsic), B, M and the reflex's K_reflex, B_reflex (default a nominal 1.5 kg, 5 N s/m and no
    reflex) matter through the encoder noise only when the delay is given: it enters the residual as
    -(K + B s + M s^2) times the noise, so the mass sets most of the SE under encoder noise. With
    `estimate_delay` the fits estimate the delay (`delay` is then the nominal reflex's true delay), the
    reflex matters through how well it pins the delay, and `draws` (default 200, else 4) fits are made.
    `on_draw`, when given, is called after each simulated fit (a progress bar's update).
    """
    mats = []
    for name, value, default in (("K", K, None), ("B", B, _B), ("M", M, _M), ("K_reflex", K_reflex, np.zeros((2, 2))),
                                 ("B_reflex", B_reflex, np.zeros((2, 2)))):
        m = np.asarray(default if value is None else value, dtype=float)
        if m.shape != (2, 2) or not np.all(np.isfinite(m)):
            raise DesignError(f"{name} must be a finite 2x2 matrix")
        mats.append(m)
    K, B, M, Kr, Br = mats
    if estimate_delay and not (np.any(Kr) or np.any(Br)):
        raise DesignError("estimate_delay needs the nominal reflex (K_reflex or B_reflex): how well the fit finds "
                          "the delay depends on it")
    rng = np.random.default_rng(seed)
    # With the delay given, the SEs are those of the nominal reflex's terms (both when there is none), which the
    # fit's reflex_terms='auto' keeps on long broadband records (tests/benchmarks/bench_reflex_terms.py); with
    # the delay estimated each draw is fitted as the experiment will be, the terms chosen by the data too: on
    # short records of a weak reflex the choice is uncertain, and a fit that keeps both terms loses power
    terms = "auto" if estimate_delay else {(True, False): "position", (False, True): "velocity"}.get(
        (bool(np.any(Kr)), bool(np.any(Br))), "both")
    kr, ki, curl, dfs, estimates = [], [], [], [], []
    protocol = {"kind": kind, "rms_m": rms, "bandwidth_hz": bandwidth, "duration_s": duration, "delay_s": delay}
    for k in range(int(draws if draws is not None else 200 if estimate_delay else 4)):
        try:
            with warnings.catch_warnings():  # a simulated draw's weak split or flat delay profile is what is
                warnings.simplefilter("ignore", DataWarning)  # being predicted, not news about the user's data
                fit = fit_cascade(_record(K, B, M, Kr, Br, delay, noise, rms, bandwidth, duration, kind, rng,
                                          seed + k), delay=None if estimate_delay else delay, reflex_terms=terms)
        except DesignError:  # too slow to separate the pathways
            nan = np.full((2, 2), np.nan)
            return CascadeDesign(nan, nan, float("nan"), float("nan"), False, protocol)
        if on_draw is not None:
            on_draw()
        kr.append(fit.matrix_se("K_r") ** 2)
        ki.append(fit.matrix_se("K_i") ** 2)
        r = fit.curl_of("reflex")
        curl.append(r["curl_se"] ** 2)
        dfs.append(fit.df)
        estimates.append(r["curl"])
    per_draw = tuple((float(c), float(np.sqrt(v)), float(d)) for c, v, d in zip(estimates, curl, dfs))
    return CascadeDesign(np.sqrt(np.mean(kr, axis=0)), np.sqrt(np.mean(ki, axis=0)), float(np.sqrt(np.mean(curl))),
                         float(np.mean(dfs)), True, protocol, per_draw if estimate_delay else (),
                         Stiffness(Kr).curl if estimate_delay else None)


def bandwidth_table(K: ArrayLike, noise: NoiseModel, *, curl: float, alpha: float = 0.05, rms: float = 0.003,
                    duration: float = 30.0, kind: str = "gaussian", draws: int = 2, seed: int = 0,
                    bandwidths=BANDWIDTHS_HZ, delays=DELAYS_S, on_draw=None, **mats) -> list[dict[str, Any]]:
    """For each bandwidth, the reflex curl SE and power at each delay of `delays` (25-40 ms by default)."""
    rows = []
    for bw in bandwidths:
        cells = {}
        for d in delays:
            des = predict_cascade(K, noise, rms=rms, bandwidth=bw, duration=duration, delay=d, kind=kind,
                                  draws=draws, seed=seed, on_draw=on_draw, **mats)
            cells[f"{1e3 * d:.0f}"] = {"reflex_curl_se": des.curl_se, "power": des.power(curl, alpha),
                                       "separable": des.separable}
        rows.append({"bandwidth_hz": bw, "delays_ms": cells,
                     "min_power": min(c["power"] for c in cells.values())})
    return rows

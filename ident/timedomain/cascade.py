"""Parallel-cascade identification in 1, 2 or 3 coordinates: intrinsic and reflex pathways, with the curl
attributed to its pathway.

Hogan's argument: muscles' intrinsic stiffness is spring-like (symmetric), so a
curl in K can only come from heteronymous reflex feedback with unequal gains.
The cascade tests it directly by separating the two pathways (Kearney, Stein &
Parameswaran 1997, in one joint; here for a joint, the 2x2 endpoint or the 3x3 one):

    F(t) = F0 - K_i d(t) - B_i d'(t) - M d''(t)          intrinsic: no delay
              - K_r d(t - tau) - B_r g(d'(t - tau))       reflex: delayed, through g

with d the displacement from the mean position and g the reflex's static
nonlinearity:

- ``linear``: g(v) = v;
- ``rectify``: half-wave-rectified stretch velocity. For one joint (d = 1) the
  joint velocity itself, max(qdot(t - tau), 0) (the ankle's parallel cascade:
  positive velocity stretches the muscle the reflex comes from). In the plane,
  per joint of the two-link arm (needs joint angles and link lengths); the
  fitted coefficients C (force per rad/s) are reported as an endpoint viscosity
  B_r = -C J^-1 at the mean posture, the gain for velocities that stretch;
- ``poly3``: v, v^2 and v^3 of each endpoint velocity component; B_r is the
  linear term.

Which reflex terms: K_r d(t - tau) + B_r g(d'(t - tau)) with both fitted is nearly collinear with the
intrinsic K, B and M (a variance-inflation factor of about 6 on K_i), so fitting a term the reflex does not
have costs the split most of its precision: on a position-only reflex (60 s at 15 Hz) adding B_r moved K_i
from 403 to 341 N/m. By default (``reflex_terms='auto'``, `select_terms`) the data choose: the single term
of the larger profile likelihood, the other added when its HAC Wald test at that term's delay rejects at
`SELECTION_ALPHA` (0.01), both kept when the single terms' likelihoods are within `PROFILE_LL_UNITS`.
Over 100 records of 60 s per truth (tests/benchmarks/bench_reflex_terms.py) the true terms were kept in
0.99 (position only), see docs/validation.md for velocity only and both; the 95 % intervals of K_i and K_r with
the selection made covered 0.943-0.958.

Filtering, derivatives, trimming and thinning are the dynamic fit's
(`ident.kinematics.filtered_kinematics`); the delayed regressors are taken from
the same filtered series `lag` samples earlier (four-point Lagrange
interpolation between samples). The delay maximises the profile likelihood
(Gaussian, -n/2 log det of the 2x2 residual covariance of a least-squares fit
on the command's regressors when the hand follows the command, else on the
measured ones) over the delays of 10-100 ms at which the pathways are separable
(below), on whole samples and then between them, or is given. Its interval and
its share of the coefficients' uncertainty come from a HAC sandwich with the
delay as one more parameter. With the delay fixed the model
is linear: least squares, or with a commanded position the command's own
filtered regressors as instruments (as in the dynamic fit), solved in one
step, which is the fixed point the parallel cascade's alternation converges
to. Standard errors are HAC, t with its df: with the command as instrument, conditional on the
instruments (`ident.hac.conditional_hac`, as in the dynamic fit; under 5 Hz coloured noise with the
delay given, z RMS 0.96-1.15 over 30 fits, against 1.02-1.22 with `_hac`), otherwise a Bartlett kernel
whose bandwidth comes from the residuals' colour (`_hac`). The delay's variance is conditional on the
command's regressors too when the profile is fitted on them.

Coloured force noise: feasible GLS (``prewhiten``, the default). The first pass above gives the force
residuals. When an AR model of them (one for all force rows, order by BIC up to `NOISE_AR_MAX_ORDER`,
Yule-Walker) has more noise at low frequencies (its spectral density at 0 Hz `NOISE_COLOUR_MIN` times or
more its smallest in the band the perturbation excites: drift, tremor, voluntary corrections), the force, every regressor and every instrument pass through its whitening
filter 1 - sum a_j q^-j and then a zero-phase low-pass at that band, and everything is estimated again on
them: the delay's profile, the coefficients and their HAC covariance. Both are linear operators applied to
every series alike, so the cascade's equation holds for the filtered series with the same coefficients and
delay; the low-pass keeps the whitening's steep gain above the noise's band from amplifying what lies
above the perturbation's, encoder noise alone, which leaked into the HAC (the intrinsic curl test's size
was 0.095 under 5 Hz noise without it). The plain profile weighs the samples as if the noise were white:
under 5 Hz coloured noise it took a second maximum of its likelihood 25 ms from the true delay (22.9
log-likelihood units above it) in 1 of 400 records of 20 s, with coefficients up to 77 SE off, and delays
2-4 ms off with coefficients 4-7 SE off in a dozen more (tests/benchmarks/bench_cascade_calibration.py).
Prewhitened, over those 400 records the delay's RMS error fell from 1.96 ms to 0.37 ms, the coefficients'
z RMS from up to 2.39 to 0.94-1.07 and their mean z from up to 0.35 to within 0.11 (docs/methods.md).

Separability. The reflex terms must not be linear combinations of the
intrinsic ones: for a slowly varying d, d(t - tau) = d - tau d' + tau^2 d''/2,
which is exactly a static hold and a ramp. The fit refuses (DesignError) when
the intrinsic columns explain more than 1 - `MIN_REFLEX_INNOVATION` of the
delayed displacement's variance, and refuses a ramp-and-hold recording (more
than one epoch) outright: a static hold mixes the two pathways.
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import NDArray
from scipy import optimize, signal, stats

from protocols.errors import DataWarning, DesignError, RecordingError
from protocols.recording import Recording

from ..checks import check_excitation, warn_if_force_sign_inverted
from .dynamic import MIN_SAMPLES
from ..kinematics import FOLLOW_TOLERANCE, filtered_kinematics, follows_command, instrument_band, reuse_filtered
from ..hac import HacResult, _bartlett_moving, conditional_hac
from .cascade_fit import (PROFILE_LL_UNITS, SELECTION_ALPHA, CascadeFit, _pathway_columns, block_wald, curl_source,
                          select_terms)

__all__ = ["CascadeFit", "fit_cascade", "REFLEX_NONLINEARITIES", "REFLEX_DYNAMICS", "REFLEX_TERMS",
           "SELECTION_ALPHA", "select_terms", "block_wald", "LOWPASS_CORNERS_HZ",
           "LOWPASS_DAMPINGS", "DELAY_RANGE_S", "MIN_REFLEX_INNOVATION",
           "FOLLOW_TOLERANCE", "curl_source", "SPLIT_RELATIVE_SE_MAX", "PROFILE_LL_UNITS"]

REFLEX_NONLINEARITIES = ("linear", "rectify", "poly3")
#: The reflex pathway's dynamics (see `fit_cascade`).
REFLEX_DYNAMICS = ("auto", "static", "lowpass")
#: The reflex's terms: its delayed displacement (K_r), its delayed velocity through g (B_r), both, or chosen by
#: the data (`fit_cascade`'s `reflex_terms`).
REFLEX_TERMS = ("auto", "position", "velocity", "both")
#: The low-pass reflex's profile grid: corners (Hz) and dampings, refined between them.
LOWPASS_CORNERS_HZ = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0)
LOWPASS_DAMPINGS = (0.4, 0.7, 1.0, 1.5)
#: The delays searched, s.
DELAY_RANGE_S = (0.010, 0.100)
#: Smallest share of the delayed displacement's variance that the intrinsic regressors may leave unexplained.
MIN_REFLEX_INNOVATION = 0.02
#: The pathways are poorly separated (a warning) when K_i's largest SE exceeds this share of the total K's size
#: (||K||_F / d; a 95 % interval wider than +/- 20 % of it): `CascadeFit.split_relative_se`. The design's own measures, `split_correlation` and
#: `split_se_ratio`, are reported but are no threshold: they do not improve with the record's length (0.998 and
#: 6.4 for both 20 s and 60 s at 15 Hz with K_r and B_r both fitted), while the relative SE does (0.02-0.04 at
#: 20-60 s and 15 Hz, whose K_i errors are within 4 %; 0.29-0.57 at 6-10 s and 4-6 Hz, whose errors are 59-98 %;
#: two such records at 4 Hz gave 0.08 with errors of 53 %, from a delay at the end of the range, which the
#: delay's own warning names). REKLAB's real ankle records: 0.06 (z_pf).
SPLIT_RELATIVE_SE_MAX = 0.10

#: The largest order of the force noise's AR model in the prewhitened (feasible GLS) second pass.
NOISE_AR_MAX_ORDER = 20
#: The second pass runs when the AR model's spectral density at 0 Hz is at least this factor above its smallest
#: value in the band the perturbation excites (`ident.kinematics.instrument_band`): low-frequency force noise
#: (5 Hz noise: 390), what GLS is for. White force noise, low-passed at the cutoff just above that band, gave
#: 3.6 (the filter's roll-off), 20 Hz noise 7: they keep the plain fit, whose delay was the more precise there
#: (0.20 against 0.31 ms RMS over 200 records). A residual that rises with frequency is the encoder noise,
#: differentiated into the intrinsic B and M terms (it is 1 at 0.05 N of force noise): weighting toward low
#: frequencies, where the pathways are nearly collinear, there cost the choice of the reflex's terms (the
#: velocity term's likelihood beat the true position term's in 1 of 4 records).
NOISE_COLOUR_MIN = 10.0


def _rv_names(kind: str, d: int) -> tuple[str, ...]:
    base = tuple(f"rv{k + 1}" for k in range(d))
    return base if kind != "poly3" else base + tuple(f"{b}^2" for b in base) + tuple(f"{b}^3" for b in base)


def _jacobian(q: NDArray, lengths) -> NDArray:
    l1, l2 = float(lengths[0]), float(lengths[1])
    s1, c1, s12, c12 = np.sin(q[0]), np.cos(q[0]), np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])


def _reflex_input(kind: str, t: NDArray, signal_: NDArray, cutoff: float, rate: float) -> NDArray:
    """The reflex pathway's input at the full rate, on the fit's frequency response: the nonlinearity g is
    applied to a velocity filtered at twice the cutoff (or 0.45 of the rate), and g's output is then filtered
    like every other regressor. A nonlinearity does not commute with the filter, so g(filtered v) would
    not match the filtered force."""
    if kind == "linear":
        return filtered_kinematics(t, signal_, None, cutoff=cutoff)[1]
    fast = filtered_kinematics(t, signal_, None, cutoff=min(2.0 * cutoff, 0.45 * rate))[1]
    g = np.maximum(fast, 0.0) if kind == "rectify" else np.column_stack([fast, fast**2, fast**3])
    return filtered_kinematics(t, g, None, cutoff=cutoff)[0]


def fit_cascade(recording: Recording, *, nonlinearity: str = "linear", delay: float | None = None,
                cutoff: float = 30.0, instrument: str = "auto", alpha: float = 0.05,
                reflex_dynamics: str = "auto", reflex_terms: str = "auto", prewhiten: bool = True,
                _noise_ar: NDArray | None = None) -> CascadeFit:
    """Separate the intrinsic and reflex pathways of a stochastic-perturbation recording (module docstring).

    Parameters
    ----------
    recording : Recording
        A stochastic (or multisine) perturbation; ramp-and-hold recordings are refused.
    nonlinearity : {'linear', 'rectify', 'poly3'}
        The reflex's static nonlinearity on the delayed velocity.
    delay : float, optional
        The reflex delay, s; default: chosen by profile likelihood over 10-100 ms.
    cutoff : float
        Low-pass corner of position and force, Hz (default 30).
    instrument : {'auto', 'command', 'none'}
        As in `fit_dynamic`: 'auto' uses the commanded displacement when the recording has one.
    alpha : float
        Level of the delay's likelihood-ratio interval (default 0.05).
    reflex_dynamics : {'auto', 'static', 'lowpass'}
        'static': the reflex is K_r d(t - tau) + B_r g(d'(t - tau)); 'lowpass': g(d'(t - tau)) through a
        second-order low-pass of unit gain whose corner and damping are profiled with the delay (module
        docstring); 'auto' (default): 'lowpass' for one joint with the rectified reflex, else 'static'.
    reflex_terms : {'auto', 'position', 'velocity', 'both'}
        The static reflex's terms: K_r d(t - tau) ('position'), B_r g(d'(t - tau)) ('velocity'), or both.
        'auto' (default) lets the data choose (`select_terms`): the single term of the larger profile
        likelihood, and the other added when its HAC Wald test in the two-term fit rejects at
        `SELECTION_ALPHA`; both are kept when the single terms' likelihoods are within `PROFILE_LL_UNITS`
        and the test does not reject. The low-pass reflex is a velocity pathway: 'velocity' only.
    prewhiten : bool
        Feasible GLS (default): when the first pass's force residuals are coloured (an AR model of order
        1-`NOISE_AR_MAX_ORDER` by BIC), the force and every regressor and instrument are filtered by that
        AR model's whitening filter and the delay, the coefficients and their HAC covariance are estimated
        again on them (module docstring). False: ordinary least squares / IV on the filtered data alone.

    Raises
    ------
    DesignError
        A ramp-and-hold recording, or a perturbation too slow to separate the pathways; a bad option.
    RecordingError
        Too few samples.
    """
    with reuse_filtered():  # the candidate fits and second passes filter the same channels once
        return _fit_cascade(recording, nonlinearity=nonlinearity, delay=delay, cutoff=cutoff, instrument=instrument,
                            alpha=alpha, reflex_dynamics=reflex_dynamics, reflex_terms=reflex_terms,
                            prewhiten=prewhiten, _noise_ar=_noise_ar)


def _fit_cascade(recording: Recording, *, nonlinearity: str, delay: float | None, cutoff: float, instrument: str,
                 alpha: float, reflex_dynamics: str, reflex_terms: str, prewhiten: bool,
                 _noise_ar: NDArray | None) -> CascadeFit:
    if nonlinearity not in REFLEX_NONLINEARITIES:
        raise DesignError(f"invalid value for the 'nonlinearity' parameter: expected one of "
                          f"{', '.join(REFLEX_NONLINEARITIES)}, but got {nonlinearity!r}")
    if instrument not in ("auto", "command", "none"):
        raise DesignError(f"invalid value for the 'instrument' parameter: expected auto, command or none, but got {instrument!r}")
    if reflex_dynamics not in REFLEX_DYNAMICS:
        raise DesignError(f"invalid value for the 'reflex_dynamics' parameter: expected one of "
                          f"{', '.join(REFLEX_DYNAMICS)}, but got {reflex_dynamics!r}")
    source = recording.source
    if recording.phase is not None and len(recording.epochs) > 1:
        raise DesignError(f"{source}: a ramp-and-hold recording ({len(recording.epochs)} epochs) cannot separate the "
                          "intrinsic and reflex pathways: during a static hold d(t - tau) = d(t), so the two "
                          "stiffnesses add up indistinguishably; use a stochastic perturbation (bandwidth >= 10 Hz)")
    if instrument == "command" and recording.commanded is None:
        raise DesignError(f"{source}: --instrument command needs the commanded position (x_cmd, ..., or --schedule)")
    if reflex_terms not in REFLEX_TERMS:
        raise DesignError(f"invalid value for the 'reflex_terms' parameter: expected one of "
                          f"{', '.join(REFLEX_TERMS)}, but got {reflex_terms!r}")
    d = recording.dof
    if reflex_dynamics == "auto":
        reflex_dynamics = "lowpass" if d == 1 and nonlinearity == "rectify" else "static"
    lowpass = reflex_dynamics == "lowpass"
    if lowpass and reflex_terms in ("position", "both"):
        raise DesignError(f"{source}: the low-pass reflex is a velocity pathway (no delayed-displacement term); "
                          "use --reflex-terms velocity or auto, or --reflex-dynamics static")
    if lowpass:
        reflex_terms = "velocity"
    elif reflex_terms == "auto":
        return select_terms(lambda terms, delay_=delay: fit_cascade(
            recording, nonlinearity=nonlinearity, delay=delay_, cutoff=cutoff, instrument=instrument, alpha=alpha,
            reflex_dynamics=reflex_dynamics, reflex_terms=terms, prewhiten=prewhiten))
    keep_pos, keep_vel = reflex_terms in ("position", "both"), reflex_terms in ("velocity", "both")
    if _noise_ar is None:  # the second pass's recording is the first's
        check_excitation(recording)
    t, x, f = recording.t, recording.position, recording.force
    n = t.size
    rate = (n - 1) / float(t[-1] - t[0])
    if not 0 < cutoff < rate / 2:
        raise DesignError(f"invalid value for the 'cutoff' parameter: expected in (0, {rate / 2:g}) Hz, but got {cutoff!r}")
    lags = np.arange(int(np.ceil(DELAY_RANGE_S[0] * rate)), int(np.floor(DELAY_RANGE_S[1] * rate)) + 1)
    if delay is not None:
        if not (isinstance(delay, (int, float)) and np.isfinite(delay) and 0 < delay <= 0.5):
            raise DesignError(f"invalid value for the 'delay' parameter: expected a number in (0, 0.5] s, but got {delay!r}")
        lags = np.array([int(round(delay * rate))])
        if lags[0] < 1:
            raise DesignError(f"the reflex delay {delay!r} s is under one sample at {rate:g} Hz")
    conv = None
    if nonlinearity == "rectify" and d == 3:
        raise DesignError(f"{source}: --reflex-nonlinearity rectify works on joint stretch velocities, and a 3-D "
                          "end-point recording has no joint model; use linear or poly3")
    if nonlinearity == "rectify" and d == 2:
        links = recording.metadata.get("link_lengths_m")
        if recording.joint_angles is None or recording.joint_angles.shape[1] != 2 or links is None:
            raise DesignError(f"{source}: --reflex-nonlinearity rectify works on joint stretch velocities, so it needs "
                              "two joint angles (q1, q2) and link_lengths_m in the metadata")
        conv = np.linalg.inv(_jacobian(recording.joint_angles.mean(axis=0), links))
    use_iv = recording.commanded is not None and instrument != "none"
    trim = max(2, int(np.ceil(3.0 / cutoff * rate))) + int(lags.max()) + 3
    step = max(1, int(rate // (5.0 * cutoff)))
    idx = np.arange(trim, n - trim)[::step]
    if idx.size < MIN_SAMPLES:
        raise RecordingError(f"{source}: {idx.size} usable samples after trimming and thinning; the cascade fit needs "
                             f"at least {MIN_SAMPLES} (about {MIN_SAMPLES * step / rate + 2 * trim / rate:.1f} s)")
    xf, v, a, y = filtered_kinematics(t, x, f, cutoff=cutoff)
    xf = xf - xf[idx].mean(axis=0)
    joint = nonlinearity == "rectify" and d == 2  # in 1-D the joint velocity is the recording's own
    rv_in = _reflex_input(nonlinearity, t, recording.joint_angles if joint else x, cutoff, rate)
    z = None
    if use_iv:
        zf, zv, za, _ = filtered_kinematics(t, recording.commanded, None, cutoff=cutoff)
        zf = zf - zf[idx].mean(axis=0)
        # the command's joint angles, to first order about the mean posture
        cmd_in = recording.commanded @ conv.T if joint else recording.commanded
        z = (zf, zv, za, _reflex_input(nonlinearity, t, cmd_in, cutoff, rate))
    y_raw = y[idx]
    # the prewhitening filter of the second pass (feasible GLS): rows t >= NOISE_AR_MAX_ORDER of
    # e_t - sum_j a_j e_(t-j), the same rows whatever the order, so that the profile likelihoods of fits
    # with different filters (the reflex terms' selection) are over the same samples
    ar = np.zeros(0) if _noise_ar is None else np.asarray(_noise_ar, dtype=float)
    skip = NOISE_AR_MAX_ORDER if _noise_ar is not None else 0

    # then low-passed (zero phase) at the band the perturbation excites: the whitening filter's gain grows
    # steeply above the noise's band, and what lies above the perturbation's is encoder noise alone, which,
    # so amplified, leaked into the HAC (the intrinsic curl test's size was 0.095 under 5 Hz noise)
    band = instrument_band(recording.commanded if use_iv else x, rate)
    band_sos = signal.butter(4, band, fs=rate / step, output="sos") if ar.size and band < 0.4 * rate / step else None

    def white(m_: NDArray) -> NDArray:
        out = m_[skip:].copy()
        for j, a_j in enumerate(ar, 1):
            out -= a_j * m_[skip - j : m_.shape[0] - j]
        return out if band_sos is None else signal.sosfiltfilt(band_sos, out, axis=0)

    y = white(y_raw)
    rows = y.shape[0]
    rv_names = _rv_names(nonlinearity, d)
    n_int = 1 + 3 * d  # intercept, d, v, a
    lp_cache: dict = {}

    def reflex_series(rv_, corner: float, damping: float, key) -> NDArray:
        if not lowpass:
            return rv_
        k_ = (key, round(corner, 9), round(damping, 9))
        if k_ not in lp_cache:
            if len(lp_cache) > 2 * len(LOWPASS_CORNERS_HZ) * len(LOWPASS_DAMPINGS) + 8:
                lp_cache.clear()
            lp_cache[k_] = _second_order(rv_, corner, damping, rate)
        return lp_cache[k_]

    bases: dict = {}

    def reflex_columns(phi, src=None) -> NDArray:
        """The reflex pathway's columns at the nonlinear parameters phi = (lag,) or (lag, corner, damping)."""
        xf_, _, _, rv_ = (xf, v, a, rv_in) if src is None else src
        if lowpass:
            return _shift(reflex_series(rv_, phi[1], phi[2], src is None), idx, phi[0])
        return np.column_stack(([_shift(xf_, idx, phi[0])] if keep_pos else [])
                               + ([_shift(rv_, idx, phi[0])] if keep_vel else []))

    def design(phi, src=None, raw: bool = False) -> NDArray:
        """The whole design: the intrinsic columns (1, d, v, a), then the reflex's; prewhitened unless `raw`."""
        key = src is None
        if key not in bases:
            xf_, v_, a_, _ = (xf, v, a, rv_in) if src is None else src
            bases[key] = np.column_stack([np.ones(idx.size), xf_[idx], v_[idx], a_[idx]])
        full = np.column_stack([bases[key], reflex_columns(phi, src)])
        return full if raw else white(full)

    # The profile on the command's regressors (free of encoder noise) when the hand follows the command: then
    # that least-squares fit is the model itself. Behind a compliant servo the hand does not (the 30 kN/m robot
    # of the synthetic arm leaves 30 % of the displacement between them at 1 mm and 15 Hz), and the command's
    # delays would absorb the servo's own lag: the profile is then on the measured regressors.
    follows = z is not None and follows_command(xf[idx], z[0][idx])  # both centred above
    profile_src = z if follows else None
    first = (float(lags[0]),) + ((LOWPASS_CORNERS_HZ[2], LOWPASS_DAMPINGS[1]) if lowpass else ())
    X0 = design(first, raw=True)
    scale = np.sqrt(np.mean(X0**2, axis=0))
    scale[scale == 0] = 1.0

    # the intrinsic columns do not move with phi: their cross-products are formed once, and each profile
    # point costs the reflex columns' products alone (normal equations in the scaled design)
    fixed = design(first, profile_src)[:, :n_int] / scale[:n_int]
    ff, fy, yy = fixed.T @ fixed, fixed.T @ y, y.T @ y

    def loglik(phi, var=None) -> float:
        """The profile log-likelihood at phi; `var`, when given, is phi's whitened, scaled reflex columns."""
        if var is None:
            var = white(reflex_columns(phi, profile_src)) / scale[n_int:]
        gram = np.empty((n_int + var.shape[1],) * 2)  # [[ff, F'V], [V'F, V'V]] (np.block's checks cost more)
        gram[:n_int, :n_int] = ff
        gram[:n_int, n_int:] = fixed.T @ var
        gram[n_int:, :n_int] = var.T @ fixed
        gram[n_int:, n_int:] = var.T @ var
        xty = np.vstack([fy, var.T @ y])
        try:
            theta_ = np.linalg.solve(gram, xty)
        except np.linalg.LinAlgError:
            return -np.inf
        sse = yy - theta_.T @ xty
        sign, logdet = np.linalg.slogdet(sse / rows)
        return float(-0.5 * rows * logdet) if sign > 0 else -np.inf

    Xi_s = design(first, raw=True)[:, :n_int] / scale[:n_int]
    Xi_gram = np.linalg.cholesky(Xi_s.T @ Xi_s)

    def unexplained(Xr: NDArray) -> NDArray:
        """Each column's share of variance that the intrinsic columns leave unexplained (normal equations on the
        scaled, fixed intrinsic columns)."""
        Xr = Xr - Xr.mean(axis=0)
        proj = np.linalg.solve(Xi_gram, Xi_s.T @ Xr)  # the explained part's coordinates, ||.||^2 = explained SS
        total = np.sum(Xr * Xr, axis=0)
        return (total - np.sum(proj * proj, axis=0)) / total

    def innovation(phi) -> float:
        """The share of the first reflex regressors' variance (the delayed displacement; the low-passed velocity
        for the low-pass reflex) that the intrinsic columns leave unexplained; the same whichever terms are
        fitted: it is the protocol's power to separate the pathways."""
        Xr = _shift(reflex_series(rv_in, phi[1], phi[2], True), idx, phi[0]) if lowpass else _shift(xf, idx, phi[0])
        return float(np.min(unexplained(Xr)))

    shapes = [(c, z_) for c in LOWPASS_CORNERS_HZ for z_ in LOWPASS_DAMPINGS] if lowpass else [()]

    def at_lags(series: NDArray) -> NDArray:
        """series (n, c) at samples idx - L for every grid lag L, side by side: (rows, lags x c), lag-major (for
        whole lags `_shift` is this gather)."""
        return series[idx[:, None] - lags[None, :]].reshape(idx.size, -1)

    def shape_row(s_) -> list[float]:
        """The profile at every lag of one shape: the lags' reflex columns gathered and whitened together (one
        filter call on the columns side by side, column for column the same numbers as one lag's at a time)."""
        xf_, _, _, rv_ = (xf, v, a, rv_in) if profile_src is None else profile_src
        if lowpass:
            series = reflex_series(rv_, s_[0], s_[1], profile_src is None)
        else:
            series = np.column_stack(([xf_] if keep_pos else []) + ([rv_] if keep_vel else []))
        width = series.shape[1]
        var = white(at_lags(series)) / np.tile(scale[n_int:], lags.size)
        return lag_logliks(var.reshape(rows, lags.size, width), s_)

    def lag_logliks(var: NDArray, s_) -> list[float]:
        """`loglik` at every lag from their reflex columns var (rows, lags, width), the lags' normal equations
        stacked and solved together (the same numbers as one lag at a time, to rounding)."""
        n_lags, width = var.shape[1:]
        p = n_int + width
        gram = np.empty((n_lags, p, p))
        gram[:, :n_int, :n_int] = ff
        gram[:, :n_int, n_int:] = (fixed.T @ var.reshape(rows, -1)).reshape(n_int, n_lags, width).transpose(1, 0, 2)
        gram[:, n_int:, :n_int] = gram[:, :n_int, n_int:].transpose(0, 2, 1)
        by_lag = np.ascontiguousarray(var.transpose(1, 2, 0))  # (lags, width, rows)
        gram[:, n_int:, n_int:] = by_lag @ by_lag.transpose(0, 2, 1)
        xty = np.empty((n_lags, p, y.shape[1]))
        xty[:, :n_int] = fy
        xty[:, n_int:] = (var.reshape(rows, -1).T @ y).reshape(n_lags, width, -1)
        try:
            theta_ = np.linalg.solve(gram, xty)
        except np.linalg.LinAlgError:  # a singular lag: each on its own, that one -inf
            return [loglik((float(L),) + s_, var[:, i]) for i, L in enumerate(lags)]
        sign, logdet = np.linalg.slogdet((yy - theta_.transpose(0, 2, 1) @ xty) / rows)
        return np.where(sign > 0, -0.5 * rows * logdet, -np.inf).tolist()

    grid = np.array([shape_row(s_) for s_ in shapes]).T  # (lags, shapes)
    logliks = grid.max(axis=1)
    best = grid.argmax(axis=1)
    best_shape = [shapes[j] for j in best]
    share_at = np.empty(lags.size)  # `innovation` at each lag and its best shape, a shape's lags in one solve
    for j in np.unique(best):
        s_ = shapes[j]
        share = unexplained(at_lags(reflex_series(rv_in, s_[0], s_[1], True) if lowpass else xf))
        share = share.reshape(lags.size, -1).min(axis=1)
        share_at[best == j] = share[best == j]
    separable = share_at >= MIN_REFLEX_INNOVATION
    if not separable.any():
        raise DesignError(f"{source}: the perturbation is too slow to separate the intrinsic and reflex pathways: the "
                          f"intrinsic regressors explain more than {100 * (1 - MIN_REFLEX_INNOVATION):.0f} % of the "
                          f"reflex regressors up to {1e3 * float(lags[-1]) / rate:.0f} ms earlier; use a stochastic "
                          "perturbation with bandwidth >= 10 Hz")
    k = int(np.argmax(np.where(separable, logliks, -np.inf)))
    best = int(lags[k])
    if delay is None:  # refine between samples: the estimates are very sensitive to the delay
        lo_ = best - 1.0 if k > 0 and separable[k - 1] else float(best)
        hi_ = best + 1.0 if k + 1 < lags.size and separable[k + 1] else float(best)
    else:
        lo_ = hi_ = float(delay * rate)
    if lowpass:  # the corner trades against the delay between grid points: the lag may move further
        ok = lags[separable]
        window = (float(max(ok.min(), best - 10)), float(min(ok.max(), best + 10))) if delay is None else (lo_, hi_)
        phi = _refine_lowpass(loglik, (float(best),) + best_shape[k], window)
    else:
        phi = (float(best) if hi_ == lo_ else float(optimize.minimize_scalar(
            lambda L: -loglik((L,)), bounds=(lo_, hi_), method="bounded", options={"xatol": 1e-3}).x),)
    lag = phi[0]
    X = design(phi, raw=True)
    named = _pathway_columns(d)
    columns = ("1",) + named["K_i"] + named["B_i"] + named["M"] + (named["K_r"] if keep_pos else ()) \
        + (rv_names if keep_vel else ())
    share = innovation(phi)
    if share < MIN_REFLEX_INNOVATION:  # a given delay the protocol cannot resolve
        raise DesignError(f"{source}: the perturbation is too slow to separate the intrinsic and reflex pathways: the "
                          f"intrinsic regressors explain {100 * (1 - share):.1f} % of the reflex regressors "
                          f"{1e3 * lag / rate:.0f} ms earlier; use a stochastic perturbation with bandwidth >= 10 Hz")

    def solve(phi_):
        Xs_ = design(phi_) / scale
        inst_ = design(phi_, z) / scale if use_iv else Xs_
        cross_ = inst_.T @ Xs_
        return np.linalg.solve(cross_, inst_.T @ y), Xs_, inst_, cross_

    theta_s, Xs, inst, cross = solve(phi)
    resid = y - Xs @ theta_s
    if prewhiten and _noise_ar is None:
        noise_ar = _noise_ar_of(resid)
        if _colour(noise_ar, band, rate / step) >= NOISE_COLOUR_MIN:  # coloured: the second pass, on the prewhitened force, regressors and instruments
            return fit_cascade(recording, nonlinearity=nonlinearity, delay=delay, cutoff=cutoff,
                               instrument=instrument, alpha=alpha, reflex_dynamics=reflex_dynamics,
                               reflex_terms=reflex_terms, _noise_ar=noise_ar)
    p = Xs.shape[1]
    scores = (resid.T[:, None, :] * inst.T[None, :, :]).reshape(d * p, rows).T  # (n, dp)
    hac = conditional_hac(inst, resid) if use_iv else _hac(scores, resid)
    bread = np.linalg.inv(np.kron(np.eye(d), cross))
    cov_s = bread @ hac.meat @ bread.T
    free = ([0] if delay is None else []) + ([1, 2] if lowpass else [])
    phi_cov = np.zeros((len(phi), len(phi)))
    if free:
        # The nonlinear parameters' uncertainty (the delay, and the low-pass's corner and damping), from the
        # estimator that chose them: the profile of the least-squares fit on `profile_src`'s regressors (the
        # reduced form when there is a command), in a HAC sandwich with them as more parameters (Gauss-Newton
        # linearisation; derivatives by central differences, over +/- half a sample for the lag, which smooths
        # over the interpolation's stencils). It is then carried into the coefficients:
        # Cov = Cov(theta | phi) + dtheta/dphi Cov(phi) dtheta/dphi^T.
        steps = {0: 0.5, 1: 0.02 * phi[1] if lowpass else 0.0, 2: 0.02}
        R = design(phi, profile_src) / scale
        pi, *_ = np.linalg.lstsq(R, y, rcond=None)
        u = y - R @ pi

        def moved(j, sign):
            return tuple(q + sign * steps[j] if i == j else q for i, q in enumerate(phi))

        G = [((design(moved(j, 1), profile_src) - design(moved(j, -1), profile_src)) / (2 * steps[j]) / scale) @ pi
             for j in free]
        m = len(free)
        sc = np.column_stack([(u.T[:, None, :] * R.T[None, :, :]).reshape(d * p, rows).T]
                             + [np.sum(u * g, axis=1) for g in G])
        jac = np.zeros((d * p + m, d * p + m))
        jac[: d * p, : d * p] = np.kron(np.eye(d), R.T @ R)
        for c, g in enumerate(G):
            jac[: d * p, d * p + c] = np.concatenate([R.T @ g[:, r] for r in range(d)])
            jac[d * p + c, : d * p] = jac[: d * p, d * p + c]
            for c2, g2 in enumerate(G):
                jac[d * p + c, d * p + c2] = float(np.sum(g * g2))
        inv = np.linalg.inv(jac)
        if use_iv and follows:  # the reduced form's regressors are the command's: condition on them
            w = np.zeros((rows, d, d * p + m))
            for r in range(d):
                w[:, r, r * p : (r + 1) * p] = R
                for c, g in enumerate(G):
                    w[:, r, d * p + c] = g[:, r]
            nl_meat = conditional_hac(w, u).meat
        else:
            nl_meat = _hac(sc, u).meat
        block = (inv @ nl_meat @ inv.T)[d * p :, d * p :]
        for a_, i_ in enumerate(free):
            for b_, j_ in enumerate(free):
                phi_cov[i_, j_] = block[a_, b_]
        D = np.column_stack([(solve(moved(j, 1))[0] - solve(moved(j, -1))[0]).T.reshape(-1) / (2 * steps[j])
                             for j in free])
        cov_s = cov_s + D @ block @ D.T
    delay_var = float(phi_cov[0, 0])  # samples^2
    unscale = np.kron(np.eye(d), np.diag(1.0 / scale))
    cov = unscale @ cov_s @ unscale
    theta = theta_s / scale[:, None]
    # VAF (about the mean): the model, and each pathway against the force the other leaves (as in the
    # parallel cascade's alternation: intrinsic against F - reflex, reflex against F - intrinsic); and the
    # intrinsic-only model's (least squares on the intrinsic columns alone), which the reflex must beat
    f_int = X[:, 1:n_int] @ theta[1:n_int]
    f_ref = X[:, n_int:] @ theta[n_int:]
    vaf = lambda target, pred: 100.0 * (1.0 - float(np.sum(((target - target.mean(0)) - (pred - pred.mean(0))) ** 2))  # noqa: E731
                                        / float(np.sum((target - target.mean(0)) ** 2)))
    alone, *_ = np.linalg.lstsq(X[:, :n_int], y_raw, rcond=None)
    vafs = {"total": vaf(y_raw, f_int + f_ref), "intrinsic": vaf(y_raw - f_ref, f_int),
            "reflex": vaf(y_raw - f_int, f_ref), "intrinsic_only": vaf(y_raw, X[:, :n_int] @ alone)}
    split_corr, split_ratio = _split_diagnostics(Xs, cov, n_int, d)
    k_i_se = np.sqrt(np.clip(np.diag(cov), 0.0, None)).reshape(d, -1)[:, 1 : 1 + d]
    k_total = theta[1 : 1 + d].T + (theta[n_int : n_int + d].T if keep_pos else 0.0)
    split_rel = float(k_i_se.max() / max(np.linalg.norm(k_total) / d, 1e-300))
    if split_rel > SPLIT_RELATIVE_SE_MAX:
        warnings.warn(f"{source}: the intrinsic and reflex pathways are poorly separated: K_i's largest standard "
                      f"error is {100 * split_rel:.0f} % of the stiffness's size (the largest intrinsic-reflex "
                      f"correlation {split_corr:.3f}), so their split is uncertain though the total K is not; a "
                      "wider perturbation bandwidth, a longer record, a larger amplitude or a known --reflex-delay "
                      "would separate them", DataWarning, stacklevel=2)
    crit = float(stats.t.ppf(1 - alpha / 2, hac.df))
    determined = True
    if delay is None:
        half = crit * np.sqrt(delay_var)
        delay_ci = (float(max(lag - half, 0.0) / rate), float((lag + half) / rate))  # a delay is not negative
        ok = np.where(separable, logliks, -np.inf)
        near = np.flatnonzero(ok >= ok.max() - PROFILE_LL_UNITS)
        several = near.size > 1 and np.any(np.diff(near) > 1)
        at_edge = near[0] == 0 or near[-1] == lags.size - 1
        # the plausible delays run into delays the perturbation cannot separate (too slow for them): the true
        # delay may lie among those, which the profile cannot see (at 6 Hz the fit stopped at 46-48 ms, the
        # shortest separable delay, for a 30 ms reflex)
        below = not at_edge and not separable[near[0] - 1]
        above = not at_edge and not separable[near[-1] + 1]
        if several or at_edge or below or above:
            determined = False
            delay_ci = (min(delay_ci[0], float(lags[0 if below else near[0]]) / rate),
                        max(delay_ci[1], float(lags[-1 if above else near[-1]]) / rate))
            why = ("several maxima" if several else
                   f"its maximum at the {'lower' if near[0] == 0 else 'upper'} end of the delays searched" if at_edge
                   else f"its maximum at the {'shortest' if below else 'longest'} delay the perturbation can "
                        f"separate from the intrinsic pathway ({'shorter' if below else 'longer'} ones are too slow "
                        "for it: a wider bandwidth separates them)")
            warnings.warn(f"{source}: the reflex delay is not determined: its profile likelihood has {why} within "
                          f"{PROFILE_LL_UNITS:g} log-likelihood units ({1e3 * lags[near[0]] / rate:.0f}-"
                          f"{1e3 * lags[near[-1]] / rate:.0f} ms of {1e3 * lags[0] / rate:.0f}-"
                          f"{1e3 * lags[-1] / rate:.0f} ms); its interval is widened to "
                          f"{1e3 * delay_ci[0]:.0f}-{1e3 * delay_ci[1]:.0f} ms and the pathways' estimates depend on "
                          "it; give --reflex-delay if it is known", DataWarning, stacklevel=2)
    else:
        delay_ci = (lag / rate, lag / rate)
    shape = None
    if lowpass:
        shape = {"corner_hz": float(phi[1]), "corner_se_hz": float(np.sqrt(max(phi_cov[1, 1], 0.0))),
                 "damping": float(phi[2]), "damping_se": float(np.sqrt(max(phi_cov[2, 2], 0.0)))}
    kind = (f"conditional on the instruments: flat-truncated kernel, residual autocovariances to "
            f"{hac.bandwidth:.0f} lags" if use_iv else
            f"Bartlett kernel, Andrews bandwidth from the residuals' colour {hac.bandwidth:.1f} samples")
    cov_type = (f"HAC ({kind} at {rate / step:g} Hz; t with {hac.df:.0f} df)"
                + ("; instrument: commanded displacement" if use_iv else "")
                + ("; delay uncertainty included" if delay is None else "; delay given")
                + (f"; GLS: prewhitened by an AR({ar.size}) model of the force noise" if ar.size else "")
                + ("; the low-pass's corner and damping uncertainty included" if lowpass else ""))
    fit = CascadeFit(params=theta, cov=cov, columns=columns, delay=lag / rate, delay_ci=delay_ci,
                      delay_given=delay is not None, profile=(lags / rate, logliks), nonlinearity=nonlinearity,
                      vaf=vafs, df=hac.df, cutoff=float(cutoff), n_samples=int(idx.size),
                      instrument="command" if use_iv else "none", source=source, cov_type=cov_type,
                      reflex_to_endpoint=conv, rate=float(rate), metadata=dict(recording.metadata),
                      reflex_dynamics=reflex_dynamics, reflex_lowpass=shape, split_correlation=split_corr,
                      split_se_ratio=split_ratio, split_relative_se=split_rel,
                      delay_determined=determined,
                      terms=tuple(t_ for t_, k_ in (("position", keep_pos), ("velocity", keep_vel)) if k_),
                      profile_loglik=float(loglik(phi)))
    warn_if_force_sign_inverted(fit.matrix("M"), fit.matrix_se("M"), fit.matrix("K_i"), recording.metadata, source)
    return fit


def _noise_ar_of(resid: NDArray[np.float64], max_order: int | None = None) -> NDArray[np.float64]:
    """The force noise's AR model for the prewhitening (feasible GLS): one filter for all force rows, its order
    0-`max_order` (default `NOISE_AR_MAX_ORDER`) by BIC on the pooled autocorrelations of the standardised
    residuals, its coefficients by Yule-Walker (a stable filter). An empty array: white (order 0)."""
    from scipy.linalg import solve_toeplitz

    top = NOISE_AR_MAX_ORDER if max_order is None else max_order
    e = (resid - resid.mean(axis=0)) / np.maximum(resid.std(axis=0), np.finfo(float).tiny)
    n, k = e.shape
    r = np.array([np.sum(e[lag:] * e[: n - lag]) for lag in range(top + 1)]) / (n * k)
    best, coef = n * k * np.log(r[0]), np.zeros(0)
    for order in range(1, top + 1):
        a = solve_toeplitz(r[:order], r[1 : order + 1])
        s2 = r[0] - a @ r[1 : order + 1]
        if s2 <= 0:
            break
        bic = n * k * np.log(s2) + order * np.log(n * k)
        if bic < best:
            best, coef = bic, a
    return coef


def _colour(ar: NDArray[np.float64], band: float, fs: float) -> float:
    """The AR model's spectral density at 0 Hz over its smallest value from 0 to `band` Hz: how much more
    noise there is at low frequencies than anywhere in the band (1: none more)."""
    if not ar.size:
        return 1.0
    f = np.linspace(0.0, min(band, fs / 2), 256)
    gain = np.abs(1.0 - np.exp(-2j * np.pi * np.outer(f, np.arange(1, ar.size + 1)) / fs) @ ar) ** -2
    return float(gain[0] / gain.min())


def _split_diagnostics(Xs: NDArray, cov: NDArray, n_int: int, d: int) -> tuple[float, float]:
    """How well the design separates the pathways: the largest |correlation| between an intrinsic coefficient
    (K_i, B_i, M) and a reflex one in `cov` (any force rows), and K_i's SE inflation by the reflex columns,
    the largest over K_i's columns of sqrt([(X'X)^-1]_jj / [(X_i'X_i)^-1]_jj) (X_i the intrinsic columns
    alone; the same residual variance: the variance-inflation factor the reflex columns cause)."""
    p = Xs.shape[1]
    sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(sd, sd)
    intrinsic = [r * p + j for r in range(d) for j in range(1, n_int)]
    reflex = [r * p + j for r in range(d) for j in range(n_int, p)]
    split_corr = float(np.max(np.abs(corr[np.ix_(intrinsic, reflex)]))) if reflex else 0.0
    full = np.diag(np.linalg.inv(Xs.T @ Xs))[1 : 1 + d]
    alone = np.diag(np.linalg.inv(Xs[:, :n_int].T @ Xs[:, :n_int]))[1 : 1 + d]
    return split_corr, float(np.sqrt(np.max(full / alone)))


def _second_order(z: NDArray[np.float64], corner: float, damping: float, rate: float) -> NDArray[np.float64]:
    """z (n, c) through wn^2 / (s^2 + 2 zeta wn s + wn^2), wn = 2 pi corner, discretised by the bilinear
    transform, from rest."""
    from scipy import signal

    wn = 2.0 * np.pi * corner
    c = 2.0 * rate  # the bilinear transform s = c (1 - 1/z) / (1 + 1/z), written out
    a0, a1, a2 = c * c + 2.0 * damping * wn * c + wn * wn, 2.0 * (wn * wn - c * c), c * c - 2.0 * damping * wn * c + wn * wn
    b = wn * wn * np.array([1.0, 2.0, 1.0]) / a0
    return signal.lfilter(b, np.array([1.0, a1 / a0, a2 / a0]), z, axis=0)


def _refine_lowpass(loglik, start: tuple[float, float, float], lag_bounds: tuple[float, float]) -> tuple:
    """Maximise the profile likelihood over (lag, corner, damping) from the best grid point (Nelder-Mead on
    (lag, log corner, damping), the lag kept within `lag_bounds` and the shape within the grid's range)."""
    lo_c, hi_c = np.log(LOWPASS_CORNERS_HZ[0]), np.log(LOWPASS_CORNERS_HZ[-1])
    lo_z, hi_z = LOWPASS_DAMPINGS[0], LOWPASS_DAMPINGS[-1]

    def unpack(u):
        return (float(np.clip(u[0], *lag_bounds)), float(np.exp(np.clip(u[1], lo_c, hi_c))), float(np.clip(u[2], lo_z, hi_z)))

    u = np.array([start[0], np.log(start[1]), start[2]])
    fixed_lag = lag_bounds[0] == lag_bounds[1]
    for _ in range(2):  # the shape at the lag, then the lag at the shape: the delay's ridge is sharp
        shape = optimize.minimize(lambda w: -loglik(unpack([u[0], *w])), u[1:], method="Nelder-Mead",
                                  options={"xatol": 1e-3, "fatol": 1e-4, "maxiter": 200,
                                           "initial_simplex": u[1:] + np.array([[0, 0], [0.2, 0], [0, 0.1]])})
        u[1:] = shape.x
        if not fixed_lag:
            u[0] = optimize.minimize_scalar(lambda L: -loglik(unpack([L, *u[1:]])), bounds=lag_bounds,
                                            method="bounded", options={"xatol": 1e-3}).x
    simplex = u + np.array([[0, 0, 0], [0.25, 0, 0], [0, 0.05, 0], [0, 0, 0.03]])
    res = optimize.minimize(lambda w: -loglik(unpack(w)), u, method="Nelder-Mead",
                            options={"xatol": 1e-4, "fatol": 1e-5, "maxiter": 300, "initial_simplex": simplex})
    return unpack(res.x if -res.fun >= loglik(unpack(u)) else u)


def _hac(scores: NDArray[np.float64], resid: NDArray[np.float64]) -> HacResult:
    """Bartlett-kernel long-run covariance of the scores, its bandwidth from the residuals' colour.

    Andrews' (1991) AR(1) plug-in, b = 1.1447 (alpha n)^(1/3) with alpha = 4 rho^2 / ((1 - rho)^2 (1 + rho)^2),
    is taken from each force residual's first autocorrelation (the largest b of the two), not from the scores:
    the scores are residuals times regressors that oscillate in the perturbation band, which an AR(1) or a
    VAR(1) prewhitening of the scores misreads (prewhitened, the curl and stiffness SEs came out 1.4-3 times
    too large under 5 Hz coloured force noise; with this bandwidth their z RMS was 1.0-1.2).
    """
    n = resid.shape[0]
    e0, e1 = resid[:-1], resid[1:]
    rho = np.clip(np.sum(e0 * e1, axis=0) / np.sum(e0 * e0, axis=0), -0.97, 0.97)
    alpha = 4 * rho**2 / ((1 - rho) ** 2 * (1 + rho) ** 2)
    b = float(max(1.0, np.max(1.1447 * (alpha * n) ** (1.0 / 3.0))))
    meat = _bartlett_moving(np.ascontiguousarray(scores.T), int(np.ceil(b)))
    return HacResult(meat=meat, bandwidth=b, df=float(max(1.5 * n / np.ceil(b), 1.0)))


def _shift(z: NDArray[np.float64], idx: NDArray[np.int64], lag: float) -> NDArray[np.float64]:
    """z at sample idx - lag for a fractional lag: four-point Lagrange (cubic) interpolation, exact to
    (w dt)^4 / 24 of the signal's bandwidth w (1e-5 at 30 Hz and 1 kHz)."""
    whole = int(np.floor(lag))
    u = lag - whole  # the point lies u samples before idx - whole
    if u < 1e-12:
        return z[idx - whole]
    pts = [z[idx - whole + 1], z[idx - whole], z[idx - whole - 1], z[idx - whole - 2]]
    s = -u  # position relative to idx - whole, in samples; the nodes sit at 1, 0, -1, -2
    w = [s * (s + 1) * (s + 2) / 6.0, -(s - 1) * (s + 1) * (s + 2) / 2.0, (s - 1) * s * (s + 2) / 2.0,
         -(s - 1) * s * (s + 1) / 6.0]
    return sum(wk * pk for wk, pk in zip(w, pts))

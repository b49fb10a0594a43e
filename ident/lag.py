"""A lag of the force behind the position that nobody declared: found, tested, and said.

F/T sensors filter, so force commonly lags position by a few ms. Every estimator here takes the force
and the position at the same instant, and a lag tau is a phase slope exp(-j w tau) in the impedance: with
5 ms the dynamic fit put B about 3 times too high (24.0/18.6 against 8/6 N s/m), Kxx 16 % low, and said
nothing. In the time domain, F(t) = -Z[d](t - tau) = -Z[d](t) + tau (K d' + B d'' + M d''') + ...: the
lag's first-order signature is the mass times the jerk, which no K, B, M model absorbs.

`force_lag` looks for it on the model every method shares (F0, K, B, M of the filtered kinematics, as in
the dynamic fit), on the commanded position's regressors when the recording has one (free of encoder noise,
whose derivatives correlate with the residual: E[j v] = -E[a^2]) when the hand follows it (within the
`ident.kinematics.FOLLOW_TOLERANCE`: behind a compliant servo the hand lags the command, and that lag read as 2-3 ms
of the force on the synthetic arm), and on the measured ones otherwise:

- the estimate: the Gaussian profile likelihood over lags of `FORCE_LAG_RANGE_S` (-10..+20 ms; positive:
  the force lags), on whole samples and then by a parabola through the best three;
- the test of no lag (the fits' assumption): the Gauss-Newton step of the lag from zero, the derivative of
  the model's force with respect to tau as one more regressor shared by the force rows, with a HAC
  covariance conditional on the regressors (`ident.hac.conditional_hac`, flat kernel; t with its df).

`warn_if_force_lags` warns (DataWarning, one line) when that test rejects at `LAG_ALPHA` and the estimate is
at least `LAG_MIN_S`, with the estimate and the option that corrects it (``--delay``: force lags position by
this much; every method but the static one).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from protocols.errors import DataWarning
from protocols.recording import Recording

__all__ = ["ForceLag", "force_lag", "warn_if_force_lags", "shift_force", "FORCE_LAG_RANGE_S", "LAG_ALPHA",
           "LAG_MIN_S", "MAX_SPAN_S"]

#: The lags searched, s (force behind position is positive).
FORCE_LAG_RANGE_S = (-0.010, 0.020)
#: Level of the test of no lag, and the smallest estimate worth a warning, s.
LAG_ALPHA = 0.001
LAG_MIN_S = 0.001
#: The test looks at the middle this many seconds of a longer record (the lag's SE is 2-300 us in 10 s, far
#: under `LAG_MIN_S`; 300 s records cost 1.5 s a fit otherwise).
MAX_SPAN_S = 30.0


@dataclass(frozen=True)
class ForceLag:
    """`force_lag`'s result: the profile estimate (s), the Gauss-Newton estimate from zero and its HAC SE (s),
    the two-sided p of no lag, its t df, and whether the command's regressors were used."""

    lag_s: float
    step_s: float
    se_s: float
    p: float
    df: float
    on_command: bool


def shift_force(recording: Recording, lag_s: float) -> Recording:
    """The recording with its force moved `lag_s` earlier against the position (a force that lagged by
    `lag_s` is then simultaneous), rounded to samples; the ends that lose their partner are dropped."""
    import dataclasses

    t = recording.t
    rate = (t.size - 1) / float(t[-1] - t[0])
    lag = int(round(lag_s * rate))
    if lag == 0:
        return recording
    n = t.size - abs(lag)
    pos, force = (slice(0, n), slice(lag, None)) if lag > 0 else (slice(-lag, None), slice(0, n))
    cut = lambda z: None if z is None else z[pos]  # noqa: E731
    return dataclasses.replace(recording, t=t[:n], position=recording.position[pos], force=recording.force[force],
                               commanded=cut(recording.commanded), joint_angles=cut(recording.joint_angles),
                               phase=cut(recording.phase), epoch=cut(recording.epoch))


def force_lag(recording: Recording, *, cutoff: float = 30.0) -> ForceLag:
    """Estimate and test a lag of the force behind the position (module docstring)."""
    from scipy import stats

    from .hac import conditional_hac
    from .kinematics import filtered_kinematics, follows_command

    t, x, f = recording.t, recording.position, recording.force
    n, d = x.shape
    rate = (n - 1) / float(t[-1] - t[0])
    span = int(MAX_SPAN_S * rate)
    if n > span:  # the middle MAX_SPAN_S: enough for the test, and each fit of a long record stays cheap
        lo = (n - span) // 2
        t, x, f = t[lo : lo + span], x[lo : lo + span], f[lo : lo + span]
        commanded = None if recording.commanded is None else recording.commanded[lo : lo + span]
        n = span
    else:
        commanded = recording.commanded
    cutoff = min(cutoff, 0.4 * rate)
    lags = np.arange(int(np.ceil(FORCE_LAG_RANGE_S[0] * rate)), int(np.floor(FORCE_LAG_RANGE_S[1] * rate)) + 1)
    trim = max(2, int(np.ceil(3.0 / cutoff * rate))) + int(np.abs(lags).max()) + 3
    step = max(1, int(rate // (5.0 * cutoff)))
    idx = np.arange(trim, n - trim)[::step]
    xf, v, a, y = filtered_kinematics(t, x, f, cutoff=cutoff)
    on_command = False
    if commanded is not None:  # the command's regressors only where the hand follows it: behind a
        # compliant servo the hand lags the command, which would read as a lag of the force
        zf, zv, za, _ = filtered_kinematics(t, commanded, None, cutoff=cutoff)
        on_command = follows_command(xf[idx] - xf[idx].mean(axis=0), zf[idx] - zf[idx].mean(axis=0))
        if on_command:
            xf, v, a = zf, zv, za
    jerk = (a[idx + 1] - a[idx - 1]) * (rate / 2.0)  # at the regression's samples
    X = np.column_stack([np.ones(idx.size), xf[idx] - xf[idx].mean(axis=0), v[idx], a[idx]])
    scale = np.sqrt(np.mean(X**2, axis=0))
    scale[scale == 0] = 1.0
    X = X / scale
    gram = X.T @ X
    chol = np.linalg.cholesky(gram)
    ll = np.empty(lags.size)
    for k, L in enumerate(lags):
        yl = y[idx + L]
        c = np.linalg.solve(chol, X.T @ yl)
        sign, logdet = np.linalg.slogdet((yl.T @ yl - c.T @ c) / idx.size)
        ll[k] = -0.5 * idx.size * logdet if sign > 0 else -np.inf
    k = int(np.argmax(ll))
    best = float(lags[k])
    if 0 < k < lags.size - 1:
        den = ll[k - 1] - 2 * ll[k] + ll[k + 1]
        if den < 0:
            best += 0.5 * (ll[k - 1] - ll[k + 1]) / den
    # the test at lag 0: y = X(t - tau) theta ~ X theta - tau X' theta, tau in samples
    y0 = y[idx]
    theta = np.linalg.solve(gram, X.T @ y0)
    u = y0 - X @ theta
    Xdot = np.column_stack([np.zeros(idx.size), v[idx], a[idx], jerk]) / scale / rate  # per sample
    g = -(Xdot @ theta)  # (n, d): d force / d tau
    p = X.shape[1]
    q = d * p + 1
    w = np.zeros((idx.size, d, q))
    for r in range(d):
        w[:, r, r * p : (r + 1) * p] = X
        w[:, r, -1] = g[:, r]
    jac = np.einsum("nrq,nrs->qs", w, w)
    inv = np.linalg.inv(jac)
    step_ = float((inv @ np.einsum("nrq,nr->q", w, u))[-1])
    hac = conditional_hac(w, u)
    se = float(np.sqrt(max((inv @ hac.meat @ inv.T)[-1, -1], 0.0)))
    p_value = float(2 * stats.t.sf(abs(step_) / se, hac.df)) if se > 0 else float("nan")
    return ForceLag(lag_s=best / rate, step_s=step_ / rate, se_s=se / rate, p=p_value, df=hac.df,
                    on_command=on_command)


def warn_if_force_lags(recording: Recording, *, cutoff: float = 30.0, method: str = "dynamic",
                       delay: float = 0.0) -> ForceLag | None:
    """Warn in one line when the force lags (or leads) the position beyond `delay` (the lag the fit already
    takes out, s); returns the `ForceLag` (None when the recording is too short to test)."""
    from protocols.errors import SpringlikeError

    try:
        found = force_lag(shift_force(recording, delay) if delay else recording, cutoff=cutoff)
    except (SpringlikeError, np.linalg.LinAlgError, ValueError):  # too short or degenerate: the fit says so
        return None
    if found.p < LAG_ALPHA and abs(found.lag_s) >= LAG_MIN_S:
        total = delay + found.lag_s
        lo, hi = (1e3 * (total + s * 1.96 * found.se_s) for s in (-1, 1))
        where = "lags" if total > 0 else "leads"
        warnings.warn(f"{recording.source}: the force {where} the position by {1e3 * abs(total):.1f} ms "
                      f"(profile likelihood; first-order {1e3 * (delay + found.step_s):.1f} ms, 95 % CI "
                      f"{lo:.1f} to {hi:.1f} ms, {'p < 1e-30' if found.p < 1e-30 else f'p = {found.p:.2g}'}): "
                      f"a force sensor's filter, or a reflex the model lacks (--method cascade)? K, B and M are "
                      f"biased by a lag unless it is taken out: --delay {total:.4f} (the {method} fit)",
                      DataWarning, stacklevel=3)
    return found

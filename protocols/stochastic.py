"""Stochastic and multisine perturbation schedules.

Each is one long epoch: a quiet ``baseline``, a min-jerk fade-in (``ramp``),
the perturbation at full strength (``hold``), a fade-out (``return``) and a
quiet ``rest``. x and y are independent.

- `stochastic`, ``kind="gaussian"``: white Gaussian noise through the
  magnitude response of a zero-phase 4th-order Butterworth low-pass at
  `bandwidth` Hz, 1 / (1 + (f / f_c)^8), applied circularly by FFT (so the
  signal is exactly band-limited and its velocity and acceleration are exact
  spectral derivatives), scaled to `rms` per axis over the full-strength part.
- `stochastic`, ``kind="prbs"``: a maximum-length binary sequence
  (scipy ``max_len_seq``), one bit every 1/(2 `bandwidth`) s, smoothed by the
  same low-pass (a robot cannot step), scaled to `rms`. x and y use different
  (shifted) sequences.

All schedules carry exact velocity and acceleration (taper included, by the
product rule with the min-jerk envelope's exact derivatives).
- `multisine`: sines at harmonics k/T of the period T inside
  [`f_min`, `f_max`] with random (seeded) phases, x on the odd harmonics and y
  on the even ones (so they are uncorrelated), equal amplitudes scaled to
  `rms`. Its velocity and acceleration are exact (taper included).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .epochs import epochs_from_labels
from .errors import ScheduleError
from .schedule import Schedule, check_samples, min_jerk

__all__ = ["stochastic", "multisine", "STOCHASTIC_KINDS"]

STOCHASTIC_KINDS = ("gaussian", "prbs")


def _check_dof(dof) -> None:
    if dof not in (1, 2, 3):
        raise ScheduleError(f"invalid value for the 'dof' parameter: expected 1, 2 or 3, but got {dof!r}")


def _check_positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
        raise ScheduleError(f"invalid value for the '{name}' parameter: expected a positive number, but got {value!r}")
    return float(value)


def _layout(duration: float, taper: float, baseline: float, rest: float, rate: float):
    check_samples(rate * (baseline + 2 * taper + duration + rest), "this stochastic schedule")
    n_base, n_taper = int(round(baseline * rate)), int(round(taper * rate))
    n_full, n_rest = int(round(duration * rate)), int(round(rest * rate))
    if n_taper < 2 or n_full < 2:
        raise ScheduleError("the perturbation and its taper must each last at least 2 samples")
    n = n_base + 2 * n_taper + n_full + n_rest
    # the labels by repeating five names (a list of n strings turned into an array cost 50 ms for 300 s)
    parts = [(name, c, e) for name, c, e in zip(("baseline", "ramp", "hold", "return", "rest"),
                                                 (n_base, n_taper, n_full, n_taper, n_rest), (-1, 0, 0, 0, -1)) if c]
    names, counts, epochs = zip(*parts)
    phase = np.repeat(np.array(names), counts)
    epoch = np.repeat(np.array(epochs, dtype=np.int64), counts)
    return n, n_base, n_taper, n_full, phase, epoch


def _envelope(n: int, n_base: int, n_taper: int, n_full: int, rate: float, order: int) -> NDArray[np.float64]:
    """The fade-in/out envelope (or its derivative of `order` in time)."""
    env = np.zeros(n)
    tau = np.arange(n_taper) / n_taper
    scale = (rate / n_taper) ** order
    start = n_base
    env[start : start + n_taper] = min_jerk(tau, order) * scale
    env[start + n_taper : start + n_taper + n_full] = 1.0 if order == 0 else 0.0
    down = start + n_taper + n_full
    env[down : down + n_taper] = (1.0 - min_jerk(tau, 0)) if order == 0 else -min_jerk(tau, order) * scale
    return env


def _finish(t, disp, phase, epoch, rate, options, velocity=None, acceleration=None) -> Schedule:
    epochs = epochs_from_labels(t, epoch, phase)
    return Schedule(t=t, displacement=disp, epoch=epoch, phase=phase, epochs=epochs, rate=float(rate),
                    options=options, velocity=velocity, acceleration=acceleration)


def stochastic(
    rms: float = 0.002,
    bandwidth: float = 10.0,
    duration: float = 30.0,
    *,
    kind: str = "gaussian",
    taper: float = 0.5,
    baseline: float = 1.0,
    rest: float = 1.0,
    rate: float = 1000.0,
    seed: int | None = 0,
    dof: int = 2,
) -> Schedule:
    """Band-limited random displacement, independent on each axis (``dof``: 1, 2 or 3; default 2).

    Parameters
    ----------
    rms : float
        RMS displacement per axis at full strength, m (default 0.002).
    bandwidth : float
        Low-pass corner, Hz (default 10).
    duration : float
        Full-strength duration, s (default 30).
    kind : {'gaussian', 'prbs'}
    taper : float
        Fade-in and fade-out durations, s (default 0.5).
    baseline, rest : float
        Quiet time before and after, s (default 1.0 each).
    rate : float
        Sampling rate, Hz.
    seed : int or None

    Examples
    --------
    >>> s = stochastic(rms=0.002, bandwidth=8, duration=10, seed=1)
    >>> bool(abs(s.displacement[s.phase == "hold"].std(axis=0) - 0.002).max() < 1e-4)
    True
    """
    rms, bandwidth, duration = (_check_positive(n, v) for n, v in (("rms", rms), ("bandwidth", bandwidth), ("duration", duration)))
    rate, taper = _check_positive("rate", rate), _check_positive("taper", taper)
    if kind not in STOCHASTIC_KINDS:
        raise ScheduleError(f"invalid value for the 'kind' parameter: expected one of {', '.join(STOCHASTIC_KINDS)}, but got {kind!r}")
    if bandwidth >= rate / 2:
        raise ScheduleError(f"invalid value for the 'bandwidth' parameter: must be below the Nyquist frequency {rate / 2:g} Hz, but got {bandwidth!r}")
    _check_dof(dof)
    n, n_base, n_taper, n_full, phase, epoch = _layout(duration, taper, baseline, rest, rate)
    rng = np.random.default_rng(seed)
    m = 2 * n_taper + n_full
    if kind == "gaussian":
        raw = rng.standard_normal((m, 2))
        if dof != 2:  # the plane's draws stay what they were; other dimensions draw their own
            raw = rng.standard_normal((m, dof)) if dof == 3 else raw[:, :1]
    else:
        bit = max(1, int(round(rate / (2.0 * bandwidth))))  # samples per PRBS bit
        nbits = max(4, int(np.ceil(np.log2(m / bit + 2))))
        from scipy import signal  # scipy.signal costs a second to import: only a PRBS needs it

        seq = np.resize(np.repeat(signal.max_len_seq(nbits)[0] * 2.0 - 1.0, bit), m)
        shifts = rng.integers(0, m, 2)
        cols = [np.roll(seq, shifts[0]), np.roll(seq[::-1], shifts[1])]
        if dof == 3:  # a third axis: the sequence reversed in halves, at its own shift
            half = seq.size // 2
            cols.append(np.roll(np.concatenate([seq[half:][::-1], seq[:half][::-1]]), int(rng.integers(0, m))))
        raw = np.column_stack(cols[:dof])
    smooth, vel, acc = _circular_lowpass(raw, bandwidth, rate)
    full = slice(n_taper, n_taper + n_full)
    smooth = smooth - smooth[full].mean(axis=0)
    gain = rms / smooth[full].std(axis=0)
    env, denv, ddenv = (_envelope(n, n_base, n_taper, n_full, rate, k)[:, None] for k in range(3))
    parts = []
    for z in (smooth * gain, vel * gain, acc * gain):
        full_z = np.zeros((n, dof))
        full_z[n_base : n_base + m] = z
        parts.append(full_z)
    s0, s1, s2 = parts
    disp = s0 * env
    velocity = s1 * env + s0 * denv
    acceleration = s2 * env + 2.0 * s1 * denv + s0 * ddenv
    options: dict[str, Any] = {"protocol": "stochastic", "kind": kind, "rms_m": rms, "bandwidth_hz": bandwidth,
                               "duration_s": duration, "taper_s": taper, "baseline_s": baseline, "rest_s": rest,
                               "rate_hz": rate, "seed": seed, "dof": dof}
    return _finish(np.arange(n) / rate, disp, phase, epoch, rate, options, velocity, acceleration)


def _circular_lowpass(raw: NDArray[np.float64], bandwidth: float, rate: float):
    """`raw` low-passed with the magnitude of a zero-phase 4th-order Butterworth, 1 / (1 + (f / f_c)^8),
    applied circularly in the frequency domain, with its exact first and second time derivatives
    (those of the trigonometric interpolant: the signal is band-limited far below Nyquist)."""
    m = raw.shape[0]
    f = np.fft.rfftfreq(m, 1.0 / rate)
    spec = np.fft.rfft(raw, axis=0) / (1.0 + (f / bandwidth) ** 8)[:, None]
    jw = (2j * np.pi * f)[:, None]
    if m % 2 == 0:
        jw[-1] = 0.0  # the Nyquist bin has no derivative of a real signal (and is ~1e-14 here anyway)
    return tuple(np.fft.irfft(spec * jw**k, n=m, axis=0) for k in range(3))


def multisine(
    rms: float = 0.002,
    f_min: float = 0.5,
    f_max: float = 10.0,
    period: float = 10.0,
    periods: int = 3,
    *,
    taper: float = 0.5,
    baseline: float = 1.0,
    rest: float = 1.0,
    rate: float = 1000.0,
    seed: int | None = 0,
    dof: int = 2,
) -> Schedule:
    """Random-phase multisine displacement with exact derivatives; axis j takes the harmonics k with
    k mod dof = (j + 1) mod dof (in the plane x the odd ones, y the even ones).

    Parameters
    ----------
    rms : float
        RMS displacement per axis at full strength, m.
    f_min, f_max : float
        Band of the excited harmonics, Hz.
    period : float
        Period T, s; frequencies are k / T.
    periods : int
        Number of periods at full strength.
    taper, baseline, rest, rate, seed
        As in `stochastic`.
    """
    rms, period = _check_positive("rms", rms), _check_positive("period", period)
    f_min, f_max = _check_positive("f_min", f_min), _check_positive("f_max", f_max)
    rate, taper = _check_positive("rate", rate), _check_positive("taper", taper)
    if int(periods) != periods or periods < 1:
        raise ScheduleError(f"invalid value for the 'periods' parameter: expected a positive integer, but got {periods!r}")
    if not f_min < f_max < rate / 2:
        raise ScheduleError(f"multisine band must satisfy 0 < f_min < f_max < {rate / 2:g} Hz, but got [{f_min}, {f_max}]")
    _check_dof(dof)
    k = np.arange(int(np.ceil(f_min * period)), int(np.floor(f_max * period)) + 1)
    groups = [k[k % dof == (j + 1) % dof] for j in range(dof)] if dof > 1 else [k]
    if any(g.size == 0 for g in groups):
        raise ScheduleError(f"multisine band [{f_min}, {f_max}] Hz holds too few harmonics of 1/{period:g} s; widen it or lengthen the period")
    duration = period * int(periods)
    n, n_base, n_taper, n_full, phase, epoch = _layout(duration, taper, baseline, rest, rate)
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    tau = t - t[n_base + n_taper]  # the sines' own clock starts at full strength
    disp, vel, acc = (np.zeros((n, dof)) for _ in range(3))
    freqs = {}
    for axis, kk in enumerate(groups):
        w = 2.0 * np.pi * kk / period
        ph = rng.uniform(0.0, 2.0 * np.pi, kk.size)
        a = rms * np.sqrt(2.0 / kk.size)  # equal amplitudes with the given RMS over whole periods
        arg = np.outer(tau, w) + ph
        s, c = np.sin(arg), np.cos(arg)
        disp[:, axis] = a * s.sum(axis=1)
        vel[:, axis] = a * (c * w).sum(axis=1)
        acc[:, axis] = -a * (s * w**2).sum(axis=1)
        freqs["xyz"[axis]] = (kk / period).tolist()
    env, denv, ddenv = (_envelope(n, n_base, n_taper, n_full, rate, o)[:, None] for o in (0, 1, 2))
    velocity = vel * env + disp * denv
    acceleration = acc * env + 2.0 * vel * denv + disp * ddenv
    options = {"protocol": "multisine", "rms_m": rms, "f_min_hz": f_min, "f_max_hz": f_max, "period_s": period,
               "periods": int(periods), "taper_s": taper, "baseline_s": baseline, "rest_s": rest, "rate_hz": rate,
               "seed": seed, "frequencies_hz": freqs, "dof": dof}
    return _finish(t, disp * env, phase, epoch, rate, options, velocity, acceleration)

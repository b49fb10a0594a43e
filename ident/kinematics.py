"""Kinematics of a recording for the time-domain and frequency-domain fits: one zero-phase low-pass on
position and force, then fourth-order central differences; the encoder noise's level and its filtered
covariance; and the band a command excites (see `ident.timedomain.dynamic` for why this filter).
"""

from __future__ import annotations

import contextlib
import threading

import numpy as np
from numpy.typing import NDArray

from protocols.errors import DesignError, RecordingError

from .checks import centred, column_median

__all__ = ["filtered_kinematics", "reuse_filtered", "filtered_noise_gain", "encoder_noise_sd", "encoder_noise_var_se",
           "instrument_band", "signal_band", "INSTRUMENT_BAND_SHARE", "SIGNAL_BAND_SNR", "MAX_NOISE_SHARE",
           "FOLLOW_TOLERANCE", "follows_command"]


#: Largest share of a regressor's filtered variance that encoder noise may make up before the
#: errors-in-variables correction is refused.
MAX_NOISE_SHARE = 0.5


#: Share of the command's acceleration power below the instrumented fit's filter corner (`instrument_band`).
INSTRUMENT_BAND_SHARE = 0.99
#: The hand "follows the command" when their filtered RMS difference is at most this share of the displacement
#: (then the command's regressors stand for the hand's: the cascade's delay profile, the force-lag test).
FOLLOW_TOLERANCE = 0.05


def follows_command(hand: NDArray[np.float64], command: NDArray[np.float64]) -> bool:
    """Whether the hand follows the command: the RMS of their difference at most `FOLLOW_TOLERANCE` of the hand's
    RMS. Both (m, d), filtered alike, at the fit's samples and centred."""
    return bool(np.sqrt(np.mean((hand - command) ** 2)) <= FOLLOW_TOLERANCE * np.sqrt(np.mean(hand**2)))


def instrument_band(command: NDArray[np.float64], rate: float) -> float:
    """Frequency (Hz) below which `INSTRUMENT_BAND_SHARE` of the command's acceleration power lies.

    With the command as instrument the estimate uses only what the command excites; above its band the
    measured kinematics carry encoder noise alone (twice differentiated, so it grows as f^2). That noise
    does not bias the instrumented estimate, but its product with the band-limited instruments has a
    long-run variance far below its variance, which the HAC's short automatic bandwidth overstates (with
    0.4 N of force noise on x and 0.05 N on y, the y row's SEs were 3 times its errors' SD at a 30 Hz
    cutoff, 1.1-1.2 times at the command's band). So the instrumented fit filters at this band when it
    lies below --cutoff. A ramp-and-hold command's steps are broadband, and leave the cutoff alone.
    """
    d = centred(command)
    spec = np.fft.rfft(d, axis=0)
    power = np.sum(spec.real**2 + spec.imag**2, axis=1)
    f = np.fft.rfftfreq(d.shape[0], 1.0 / rate)
    cum = np.cumsum(power * f**4)
    if not cum[-1] > 0:
        return rate / 2
    return float(f[min(int(np.searchsorted(cum, INSTRUMENT_BAND_SHARE * cum[-1])), f.size - 1)])


#: The measured position's signal band ends where its spectrum falls to this multiple of the encoder noise's.
SIGNAL_BAND_SNR = 10.0


def signal_band(position: NDArray[np.float64], rate: float, snr: float | tuple[float, ...] = SIGNAL_BAND_SNR
                ) -> float | tuple[float, ...]:
    """Highest frequency (Hz) at which the measured position's spectrum (Welch, 2 s segments, summed over the
    axes) is still `snr` times the white encoder noise's (`encoder_noise_sd`); `rate` / 2 when the
    noise is not resolved. A tuple of ratios gives a tuple of bands, from one spectrum.

    Without a command the least-squares fits see the encoder noise in their regressors; above this band the
    measured position is noise alone, so there the fit's directions are attenuated toward zero (errors in
    variables) and their covariance, which takes the regressors as fixed, is not theirs.
    """
    from scipy import signal

    ratios = np.atleast_1d(np.asarray(snr, dtype=float))
    x = np.asarray(position, dtype=float)
    noise = float(np.sum(encoder_noise_sd(x) ** 2)) * 2.0 / rate  # one-sided PSD of white noise, summed over axes
    if not noise > 0:
        bands = [rate / 2] * ratios.size
    else:
        f, pxx = signal.welch(x - x.mean(axis=0), fs=rate, nperseg=min(x.shape[0], int(2 * rate)), axis=0)
        total = np.sum(pxx, axis=1)
        bands = []
        for ratio in ratios:
            above = np.nonzero(total >= ratio * noise)[0]
            bands.append(float(f[above[-1]]) if above.size else rate / 2)
    return tuple(bands) if np.ndim(snr) else bands[0]


_D1 = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0  # fourth-order central stencils, offsets -2..2
_D2 = np.array([-1.0, 16.0, -30.0, 16.0, -1.0]) / 12.0


def _differences(shifted: list[NDArray], dt: float) -> tuple[NDArray, NDArray]:
    """The fourth-order central first and second differences from the five shifted series x(i - 2)..x(i + 2),
    summed term by term (a stack of the five shifted copies took 5 times the series' memory)."""
    v = np.zeros_like(shifted[0])
    a = np.zeros_like(shifted[0])
    for c1, c2, z in zip(_D1, _D2, shifted):
        if c1:
            v += c1 * z
        if c2:
            a += c2 * z
    v /= dt
    a /= dt * dt
    return v, a


_reuse = threading.local()


@contextlib.contextmanager
def reuse_filtered():
    """Within it (nested: the outermost counts), `filtered_kinematics` of the same arrays with the same options
    is computed once and its results are read-only, for inputs that are read-only themselves (a Recording's):
    the cascade's candidate fits of one recording (the terms' selection, each with its second pass) filtered the
    same channels 7-8 times, a third of their time."""
    if getattr(_reuse, "memo", None) is not None:
        yield
        return
    _reuse.memo = {}
    try:
        yield
    finally:
        _reuse.memo = None


def filtered_kinematics(t: NDArray, x: NDArray, f: NDArray, *, cutoff: float, order: int = 2,
                        at: NDArray | None = None):
    """Zero-phase low-pass of position and force with one filter, then fourth-order central differences.

    Returns (x_f, v, a, f_f), each (n, d), or only at the sample indices `at`
    (which must be at least 2 samples from either end). The samples must be
    evenly spaced (within 1 %). Inside `reuse_filtered`, computed once per inputs and options.
    """
    memo = getattr(_reuse, "memo", None)
    if memo is None or any(z is not None and z.flags.writeable for z in (t, x, f, at)):
        return _filtered(t, x, f, cutoff, order, at)  # only a Recording's arrays (read-only) are kept: a new
        # array each call (the reflex nonlinearity's input) would only fill the memo, and one that can change
        # must not be matched by its id
    key = (id(t), id(x), id(f), id(at), float(cutoff), int(order))
    if key not in memo:  # the inputs are held with the result, so that their ids stay theirs
        out = _filtered(t, x, f, cutoff, order, at)
        for z in out:
            if z is not None:
                z.flags.writeable = False
        memo[key] = ((t, x, f, at), out)
    return memo[key][1]


def _filtered(t: NDArray, x: NDArray, f: NDArray, cutoff: float, order: int, at: NDArray | None):
    n = t.size
    dt = float(t[-1] - t[0]) / max(n - 1, 1)
    dt_all = np.diff(t)
    if dt_all.min() < 0.99 * dt or dt_all.max() > 1.01 * dt:
        raise RecordingError("the dynamic fit needs evenly spaced samples; resample the recording first")
    rate = 1.0 / dt
    if not 0 < cutoff < rate / 2:
        raise DesignError(f"invalid value for the 'cutoff' parameter: expected in (0, {rate / 2:g}) Hz, but got {cutoff!r}")
    if n < 16:
        raise RecordingError(f"{n} samples are too few to filter and differentiate")
    from scipy import signal  # loaded by the fits that filter (a second to import)

    sos = signal.butter(order, cutoff, fs=rate, output="sos")
    d = x.shape[1]
    both = np.empty((d if f is None else 2 * d, n))  # (2d, n): contiguous rows
    channels = [x[:, j] for j in range(d)] + ([] if f is None else [f[:, j] for j in range(f.shape[1])])
    for row, column in enumerate(channels):
        both[row] = signal.sosfiltfilt(sos, column)  # a channel at a time: the filter's copies are of one channel
    idx = np.arange(2, n - 2) if at is None else np.asarray(at)
    steps = np.diff(idx)
    if idx.size > 1 and np.all(steps == steps[0]):  # a regular grid: strided views instead of gathers
        lo, st = int(idx[0]), int(steps[0])
        hi = int(idx[-1]) + 1
        shifted = [both[:d, lo + k : hi + k : st] for k in range(-2, 3)]
    else:
        shifted = [both[:d, idx + k] for k in range(-2, 3)]  # 5 x (d, m)
    v, a = _differences(shifted, dt)
    ff = None if f is None else both[d:]
    if at is not None:
        return both[:d, idx].T, v.T, a.T, None if ff is None else ff[:, idx].T
    pad = lambda z: np.concatenate([np.repeat(z[:, :1], 2, 1), z, np.repeat(z[:, -1:], 2, 1)], axis=1).T  # noqa: E731
    return both[:d].T, pad(v), pad(a), None if ff is None else ff.T


def filtered_noise_gain(rate: float, cutoff: float, order: int = 2, *, lags: NDArray | None = None
                        ) -> NDArray[np.float64]:
    """3 x 3 covariance of (x, v, a) of unit-variance white position noise after `filtered_kinematics`.

    The impulse response of the zero-phase filter and of the two stencils, squared and summed;
    x and a are negatively correlated, v is uncorrelated with both (odd against even responses).
    With `lags` (samples, >= 0): the autocovariances E[n_t n_(t-l)^T], (len(lags), 3, 3).
    """
    half = int(np.ceil(40.0 * rate / cutoff)) + (0 if lags is None else int(np.max(lags, initial=0)))
    imp = np.zeros(2 * half + 1)
    imp[half] = 1.0
    from scipy import signal

    h = signal.sosfiltfilt(signal.butter(order, cutoff, fs=rate, output="sos"), imp)
    dt = 1.0 / rate
    hv = np.convolve(h, _D1[::-1], mode="same") / dt
    ha = np.convolve(h, _D2[::-1], mode="same") / (dt * dt)
    cols = np.stack([h, hv, ha])
    if lags is None:
        return cols @ cols.T
    return np.stack([cols[:, : cols.shape[1] - lag] @ cols[:, lag:].T for lag in np.asarray(lags, dtype=int)])


def encoder_noise_var_se(position: NDArray[np.float64], blocks: int = 20) -> NDArray[np.float64]:
    """Standard error of `encoder_noise_sd`'s square per axis, m^2: the spread of the estimate over
    `blocks` contiguous blocks of the record, divided by sqrt(blocks)."""
    parts = np.array_split(np.asarray(position, dtype=float), blocks)
    est = np.array([encoder_noise_sd(p_) ** 2 for p_ in parts if p_.shape[0] > 50])
    if est.shape[0] < 2:
        return np.zeros(np.shape(position)[1])
    return est.std(axis=0, ddof=1) / np.sqrt(est.shape[0])


def encoder_noise_sd(position: NDArray[np.float64]) -> NDArray[np.float64]:
    """White position-noise SD per axis from fifth differences, 1.4826 MAD / sqrt(252), m.

    A perturbation at f Hz logged at rate r leaks (2 pi f / r)^5 of its amplitude into
    the fifth difference: about 1 nm for a 4 mm, 12 Hz signal at 1 kHz.
    """
    d5 = np.diff(position, n=5, axis=0)
    return 1.4826 * column_median(np.abs(d5 - column_median(d5))) / np.sqrt(252.0)



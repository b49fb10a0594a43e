"""Frequency response: recovery, calibration of the parametric SEs and of the bands over seeded
repeats, and the closed-loop bias that the command as instrument removes (tests/ident/closed_loop.py)."""

import numpy as np
import pytest
from scipy import signal, stats

from ident import fit_frf
from ident.frequency.frf import welch_dof
from protocols import DesignError, RecordingError, stochastic
from synthetic import LinearSubject, Noise

from . import closed_loop

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("frf")

K, B, M = closed_loop.K, closed_loop.B, closed_loop.M


def _open_loop(seed, noise=Noise(0.2, 20e-6), duration=60.0):
    sched = stochastic(rms=0.002, bandwidth=10.0, duration=duration, seed=seed)
    return LinearSubject(K=K, B=B, M=M, noise=noise).simulate(sched, seed=100 + seed)


def _true_z(f):
    w = 2 * np.pi * f
    return K[None] + 1j * w[:, None, None] * B[None] - (w**2)[:, None, None] * M[None]


def test_window_constants():
    """Hann: 50 % overlap keeps ~95 % of the averages."""
    w = signal.get_window("hann", 4000)
    # Hann's 50 % overlap correlation is 1/6 (Harris 1978); Welch's variance factor adds 2 (1 - 1/K) (1/6)^2
    assert welch_dof(w, 2000, 29) == pytest.approx(29 / (1 + 2 * (28 / 29) / 36), rel=1e-3)


@pytest.mark.parametrize("detrend", ["constant", "linear"])
@pytest.mark.parametrize("nperseg, noverlap", [(1000, 500), (999, 300), (256, 0)])
def test_cross_spectra_are_scipy_csd(nperseg, noverlap, detrend):
    """Every pair of `_cross_spectra` equals scipy.signal.csd's (one call per pair) to 1e-13, odd and even
    segment lengths, with and without overlap, more segments than one block; the channels under the window's
    derivatives are csd's of the same detrended segments under w' and w'' (a Hann window's, written out)."""
    from ident.frequency.frf import _SEGMENT_BLOCK, _cross_spectra

    rng = np.random.default_rng(0)
    x = rng.standard_normal((40011, 3)).cumsum(axis=0) * 0.01 + rng.standard_normal((40011, 3))
    f, G = _cross_spectra(x, 1000.0, nperseg, noverlap, "hann", detrend=detrend, moments=slice(1, 3))
    assert (40011 - nperseg) // (nperseg - noverlap) + 1 > _SEGMENT_BLOCK and G.shape[1:] == (7, 7)
    for j in range(3):
        for i in range(3):
            ff, ref = signal.csd(x[:, j], x[:, i], fs=1000.0, nperseg=nperseg, noverlap=noverlap, window="hann",
                                 detrend=detrend)
            np.testing.assert_allclose(f, ff)
            np.testing.assert_allclose(G[:, j, i], ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    # w' and w'' of the periodic Hann window 0.5 - 0.5 cos(2 pi t / N), per second at 1 kHz
    t = np.arange(nperseg)
    w = 0.5 - 0.5 * np.cos(2 * np.pi * t / nperseg)
    w1 = np.pi * 1000.0 / nperseg * np.sin(2 * np.pi * t / nperseg)
    w2 = 2 * (np.pi * 1000.0 / nperseg) ** 2 * np.cos(2 * np.pi * t / nperseg)
    step = nperseg - noverlap
    segs = signal.detrend(np.lib.stride_tricks.sliding_window_view(x, nperseg, axis=0)[::step], type=detrend, axis=-1)
    scale = 1.0 / (1000.0 * np.sum(w**2) * segs.shape[0])
    for k, wk in ((3, w1), (5, w2)):
        for l in (1, 2):
            ref = np.einsum("sf,sf->f", np.fft.rfft(segs[:, 0] * w, axis=-1).conj(), np.fft.rfft(segs[:, l] * wk, axis=-1))
            ref[1:-1 if nperseg % 2 == 0 else None] *= 2
            got = G[:, 0, k + l - 1]
            np.testing.assert_allclose(got, ref * scale, rtol=0, atol=1e-10 * np.abs(ref * scale).max())  # w1, w2 by FFT here


def test_noise_free_recovery_and_the_sign_convention():
    """Z = K + jwB - w^2 M: without noise the fitted K, B, M are within 1e-5 of their largest entry (measured
    7e-7, 5e-7, 6e-8: the window's leakage is modelled exactly; the first-order smoothing correction before left
    0.1-0.9 %), and the raw Z within 2 % of its largest value at 1-8 Hz (it carries the window's smoothing bias,
    1.5 % at most here, which the parametric fit models)."""
    fit = fit_frf(_open_loop(0, noise=Noise(0.0, 0.0)))
    assert np.max(np.abs(fit.K - K)) < 1e-5 * np.abs(K).max()
    assert np.max(np.abs(fit.B - B)) < 1e-5 * np.abs(B).max()
    assert np.max(np.abs(fit.M - M)) < 1e-5 * np.abs(M).max()
    sel = (fit.frequencies_hz >= 1.0) & (fit.frequencies_hz <= 8.0)
    rel = np.abs(fit.impedance[sel] - _true_z(fit.frequencies_hz[sel])) / np.abs(_true_z(fit.frequencies_hz[sel])).max()
    assert rel.max() < 0.02
    # not 1 without noise: near 2 Hz, where Kxx - w^2 Mxx crosses zero, leakage from the neighbouring bins
    # lowers it to 0.91
    assert np.all(fit.coherence[sel] > 0.9)
    assert np.median(fit.coherence[sel]) > 0.99


@pytest.fixture(scope="module")
def open_loop_fits():
    return [fit_frf(_open_loop(seed)) for seed in range(30)]


def test_parametric_standard_errors_are_calibrated(open_loop_fits):
    """30 records: the standardised errors of K and M have RMS 1 (0.85-1.2 over 120 entry-records)
    and no bias; fitting every bin instead of every third (correlated bins) fails this. B's too, within
    0.85-1.35 on the diagonal as well, and its t intervals cover 0.90-0.99 (measured: RMS 1.10, diagonal 0.96,
    coverage 0.958; K 1.10, M 1.05); with the nonparametric residual's variance as the weights (it holds the
    leakage) the diagonal B's RMS was 0.6-0.7."""
    for name, truth in (("K", K), ("M", M)):
        z = np.array([(getattr(f, name) - truth) / getattr(f, f"{name}_se") for f in open_loop_fits])
        rms = np.sqrt(np.mean(z**2))
        assert 0.85 <= rms <= 1.2, (name, rms)
        assert abs(z.mean()) < 0.25, (name, z.mean())
    z = np.array([(f.B - B) / f.B_se for f in open_loop_fits])
    assert 0.85 <= np.sqrt(np.mean(z**2)) <= 1.35 and 0.85 <= np.sqrt(np.mean(z[:, [0, 1], [0, 1]] ** 2)) <= 1.35
    q = np.array([stats.t.ppf(0.975, f.B_df) for f in open_loop_fits])[:, None, None]
    assert 0.90 <= np.mean(np.abs(z) <= q) <= 0.99, np.mean(np.abs(z) <= q)
    assert abs(z.mean()) < 0.25, z.mean()


def test_impedance_discs_cover_95_percent(open_loop_fits):
    """The (1 - alpha) disc of each element (radius from F(2, 2(n_d - 2))) holds the true Z at the
    band's bins about 95 % of the time (0.93-0.98); without the coherence (the whole force power as
    noise) it covers 1.00."""
    inside = []
    for f in open_loop_fits:
        sel = (f.frequencies_hz >= 0.5) & (f.frequencies_hz <= 10.0)
        _, hi = f.bands(0.05)
        r = hi - np.abs(f.impedance)  # the radius the reported bands carry
        np.testing.assert_allclose(r, np.sqrt(f.impedance_var * stats.f.ppf(0.95, 2, f.dof)))
        inside.append(np.abs(f.impedance - _true_z(f.frequencies_hz))[sel] <= r[sel])
    cover = np.concatenate(inside).mean()
    assert 0.93 <= cover <= 0.98, cover
    lo, hi = open_loop_fits[0].bands()
    assert np.all(lo <= np.abs(open_loop_fits[0].impedance)) and np.all(np.abs(open_loop_fits[0].impedance) <= hi)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_command_as_instrument_removes_the_closed_loop_bias(seed):
    """Behind a 3 kN/m servo, 2 N of the hand's own force noise moves the handle: the direct estimate
    of Kxx and Kyy is more than 4 SE low; with the command as instrument every K and M entry is within 3 SE."""
    rec = closed_loop.recording(seed)
    direct = fit_frf(rec, instrument="none")
    iv = fit_frf(rec, instrument="command")
    assert direct.instrument == "none" and iv.instrument == "command"
    z_direct = (direct.K - K) / direct.K_se
    assert z_direct[0, 0] < -4 and z_direct[1, 1] < -4, z_direct
    for name, truth in (("K", K), ("M", M)):
        z = (getattr(iv, name) - truth) / getattr(iv, f"{name}_se")
        assert np.all(np.abs(z) < 3), (name, z)


def test_compliant_servo_target_the_direct_bias_exceeds_3_se_and_the_instrumented_stays_under_1():
    """Issue 12's target: behind a 3 kN/m servo with 0.5 N of the hand's force noise, records of 300 s (at 60 s
    the direct bias is 2 SE, too little to tell apart): over 24 records the direct estimate's Kxx and Kyy are more
    than 3 SE low on average; over 72 the instrumented K's mean standardised error is under 1 in every entry and
    its RMS within 0.75-1.3 (measured: means within 0.15, RMS 0.87-1.20, the direct mean -3.15 and -3.18; on seeds 8-31 alone Kxx's RMS is 1.45,
    on 32-55 0.96 and on 56-79 1.15, so 24 records were too few to hold the band; the estimator before the exact
    leakage terms had 1.26, 1.07 and 1.45 there, with Kxx's mean -0.64 to -0.77 on the last 48)."""
    z_direct, z_iv = [], []
    for seed in range(8, 80):
        rec = closed_loop.recording(seed, noise_n=0.5, duration=300.0)
        if seed < 32:
            direct = fit_frf(rec, instrument="none")
            z_direct.append((direct.K - K) / direct.K_se)
        iv = fit_frf(rec, instrument="command")
        z_iv.append((iv.K - K) / iv.K_se)
    bias_direct, bias_iv = np.mean(z_direct, axis=0), np.mean(z_iv, axis=0)
    assert bias_direct[0, 0] < -3 and bias_direct[1, 1] < -3, bias_direct
    assert np.all(np.abs(bias_iv) < 1), bias_iv
    rms = np.sqrt(np.mean(np.square(z_iv), axis=0))
    assert np.all((0.75 <= rms) & (rms <= 1.3)), rms


def test_coherence_follows_theory_and_the_parameters_agree_with_the_dynamic_fit():
    """60 s records at 0.2, 1 and 3 N of white force noise: the multiple coherence is the theory's,
    S / (S + 2 sigma^2 / fs) with S the noise-free force spectrum (median difference in the band under 0.02;
    near 2 Hz, where Kxx - w^2 Mxx crosses zero, leakage lowers it by up to 0.14), above 0.95 at 0.2 N and
    falling with the noise; and K, B, M from the frequency response agree with the time-domain dynamic fit of
    the same record within 2 of the frf SEs (the issue's target)."""
    from ident import fit_dynamic
    from ident.frequency.frf import _cross_spectra

    sched = stochastic(rms=0.002, bandwidth=10.0, duration=60.0, seed=3)
    clean = LinearSubject(K=K, B=B, M=M, noise=Noise(0.0, 0.0)).simulate(sched, seed=103)
    means = []
    for noise in (0.2, 1.0, 3.0):
        rec = LinearSubject(K=K, B=B, M=M, noise=Noise(noise, 20e-6)).simulate(sched, seed=103)
        fit = fit_frf(rec)
        _, G = _cross_spectra(clean.force, rec.rate, 4000, 2000, "hann")
        signal_power = np.einsum("fii->fi", G).real[1:]
        theory = signal_power / (signal_power + 2 * noise**2 / rec.rate)
        sel = (fit.frequencies_hz >= 0.5) & (fit.frequencies_hz <= 10.0)
        assert np.median(np.abs(fit.coherence[sel] - theory[sel])) < 0.02, noise
        means.append(fit.coherence[sel].mean())
        if noise == 0.2:
            dyn = fit_dynamic(rec)
            for name in ("K", "B", "M"):
                z = (getattr(fit, name) - getattr(dyn, name)) / getattr(fit, f"{name}_se")
                assert np.all(np.abs(z) < 2), (name, z)
    assert means[0] > 0.95 and means[0] > means[1] > means[2], means


def test_bad_options_and_short_records():
    rec = _open_loop(0, duration=60.0)
    with pytest.raises(DesignError, match="'band'"):
        fit_frf(rec, band=(5.0, 1.0))
    with pytest.raises(RecordingError, match="too short for 30 s segments"):
        fit_frf(rec, segment=30.0)
    bare = type(rec)(t=rec.t, position=rec.position, force=rec.force)
    with pytest.raises(RecordingError, match="needs the commanded position"):
        fit_frf(bare, instrument="command")
    assert fit_frf(bare).instrument == "none"


def test_handle_mass_is_removed_from_m_and_z():
    """A 0.4 kg handle beyond the sensor: the dynamic and frf fits see M + 0.4 I; --handle-mass 0.4 gives
    the hand's M back (within its SEs) and leaves K, B and their SEs as they were."""
    from ident import fit_dynamic, remove_handle_mass

    sched = stochastic(rms=0.002, bandwidth=10.0, duration=60.0, seed=4)
    rec = LinearSubject(K=K, B=B, M=M + 0.4 * np.eye(2), noise=Noise(0.2, 20e-6)).simulate(sched, seed=5)
    for fit in (fit_dynamic(rec), fit_frf(rec)):
        assert np.all(np.abs(fit.M - M - 0.4 * np.eye(2)) < 4 * fit.M_se)
        hand = remove_handle_mass(fit, 0.4)
        assert np.all(np.abs(hand.M - M) < 4 * hand.M_se), hand.M
        np.testing.assert_array_equal(hand.K, fit.K)
        np.testing.assert_array_equal(hand.K_se, fit.K_se)
        np.testing.assert_array_equal(hand.M_se, fit.M_se)
        assert hand.metadata["handle_mass_kg"] == 0.4
    w2 = (2 * np.pi * fit.frequencies_hz) ** 2
    np.testing.assert_allclose(hand.impedance - fit.impedance, w2[:, None, None] * 0.4 * np.eye(2))


def test_the_closed_loop_simulator_equals_scipy_lsim():
    """closed_loop.lsim_modal (the fast path the closed-loop cases use) against scipy.signal.lsim itself."""
    rng = np.random.default_rng(5)
    Mi, Ks = np.linalg.inv(M), 3000.0 * np.eye(2)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ (K + Ks), -Mi @ (B + 30.0 * np.eye(2))]])
    Bu = np.block([[np.zeros((2, 4))], [Mi @ Ks, Mi]])
    t = np.arange(3000) / 1000.0
    U = rng.standard_normal((t.size, 4)) * [0.002, 0.002, 1.0, 1.0]
    _, y, _ = signal.lsim((A, Bu, np.eye(4), np.zeros((4, 4))), U, t)
    np.testing.assert_allclose(closed_loop.lsim_modal(A, Bu, U, 1e-3), y, rtol=0, atol=1e-9 * np.abs(y).max())


def test_the_leakage_windows_are_exact_and_others_are_refused():
    """The leakage identity needs a cosine-sum window vanishing at its ends: Blackman's noise-free K, B, M are
    within 1e-5 as Hann's are (measured 5e-7); Hamming (not zero at its ends) and Tukey (not a cosine sum) are
    refused with one line, not fitted with a wrong identity."""
    rec = _open_loop(0, noise=Noise(0.0, 0.0))
    fit = fit_frf(rec, window="blackman")
    for name, truth in (("K", K), ("B", B), ("M", M)):
        assert np.abs(getattr(fit, name) - truth).max() < 1e-5 * np.abs(truth).max(), name
    for window in ("hamming", "tukey"):
        with pytest.raises(DesignError, match="cosine sum vanishing at its ends"):
            fit_frf(rec, window=window)

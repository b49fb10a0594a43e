"""The frequency response of a multisine at its excited lines (ident.frequency.lines): issue 12's multisine
targets, on linear subjects with known K, B, M."""

import numpy as np
import pytest

from ident import fit_dynamic, fit_frf
from protocols import DataWarning, DesignError, RecordingError, multisine, stochastic
from synthetic import LinearSubject, Noise

from . import closed_loop

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("frf_lines")

K, B, M = closed_loop.K, closed_loop.B, closed_loop.M


def _rec(seed, noise=Noise(0.2, 20e-6), **options):
    return LinearSubject(K=K, B=B, M=M, noise=noise).simulate(multisine(seed=seed, **options), seed=100 + seed)


def _true_z(f):
    w = 2 * np.pi * f
    return K[None] + 1j * w[:, None, None] * B[None] - (w**2)[:, None, None] * M[None]


def test_noise_free_lines_give_k_b_m_exactly_and_z_to_the_interpolation():
    """Each column is measured at its own lines, so without noise K, B, M are exact (1e-9); the other
    column, interpolated between the neighbouring lines, errs by |Z''| h^2 / 8 (1e-4 of |Z| here)."""
    fit = fit_frf(_rec(0, Noise(0.0, 0.0)))
    assert fit.spectrum == "lines" and fit.to_dict()["spectrum"] == "lines"
    for name, truth in (("K", K), ("B", B), ("M", M)):
        assert np.max(np.abs(getattr(fit, name) - truth)) < 1e-9 * np.abs(truth).max(), name
    excited = np.round(np.array(fit.metadata["protocol"]["frequencies_hz"]["x"]
                                + fit.metadata["protocol"]["frequencies_hz"]["y"]), 6)
    assert set(np.round(fit.frequencies_hz, 6)) <= set(excited)  # every frequency is an excited line
    rel = np.abs(fit.impedance - _true_z(fit.frequencies_hz)) / np.abs(_true_z(fit.frequencies_hz)).max()
    assert rel.max() < 3e-4
    assert np.all(fit.coherence > 0.999)


@pytest.fixture(scope="module")
def line_fits():
    return [fit_frf(_rec(seed)) for seed in range(30)]


def test_impedance_within_its_band_at_the_excited_lines(line_fits):
    """Issue 12: each element of Z within its 95 % band at >= 93 % of the excited frequencies (0.93-0.975
    over 30 records, every element; with half the variance, 0.78-0.81)."""
    inside = []
    for f in line_fits:
        _, hi = f.bands(0.05)
        inside.append(np.abs(f.impedance - _true_z(f.frequencies_hz)) <= hi - np.abs(f.impedance))
    per_element = np.concatenate(inside).mean(axis=0)
    assert np.all((0.93 <= per_element) & (per_element <= 0.975)), per_element


def test_parametric_standard_errors_are_calibrated(line_fits):
    """30 records: the standardised errors of K, B and M have RMS 0.85-1.2 and no bias (a variance half
    the right one gives 1.4; the 8-bin noise estimate gave 1.15-1.29 over 100 records)."""
    for name, truth in (("K", K), ("B", B), ("M", M)):
        z = np.array([(getattr(f, name) - truth) / getattr(f, f"{name}_se") for f in line_fits])
        rms = np.sqrt(np.mean(z**2))
        assert 0.85 <= rms <= 1.2, (name, rms)
        assert abs(z.mean()) < 0.25, (name, z.mean())


def test_lines_agree_with_the_dynamic_fit():
    """Issue 12: K, B and M from the frequency domain within 2 SE of the time-domain dynamic fit."""
    for seed in range(3):
        rec = _rec(seed)
        lines, dyn = fit_frf(rec), fit_dynamic(rec)
        for name in "KBM":
            gap = np.abs(getattr(lines, name) - getattr(dyn, name)) / getattr(lines, f"{name}_se")
            assert np.all(gap < 2.0), (seed, name, gap)


def test_coherence_follows_theory():
    """Issue 12: > 0.95 at 0.2 N, and falling with noise as theory says, S / (S + N sigma^2) at each line
    (S the noise-free force's power there, N the samples of the window): median difference < 0.02 at 0.2,
    1 and 3 N (no encoder noise)."""
    clean = fit_frf(_rec(4, Noise(0.0, 0.0)))
    means = []
    for sigma in (0.2, 1.0, 3.0):
        rec = _rec(4, Noise(sigma, 0.0))
        fit = fit_frf(rec)
        n = 30 * int(round(rec.rate))  # 3 periods of 10 s
        # the force at each line of the noise-free record: -Z D, from its exact Z and its displacement
        ref = LinearSubject(K=K, B=B, M=M, noise=Noise(0.0, 0.0)).simulate(multisine(seed=4), seed=104)
        hold = np.flatnonzero(ref.phase == "hold")[:n]
        F = np.fft.rfft(ref.force[hold] - ref.force[hold].mean(axis=0), axis=0)
        bins = np.round(fit.frequencies_hz * 30).astype(int)
        s = np.abs(F[bins]) ** 2
        theory = s / (s + n * sigma**2)
        assert np.median(np.abs(fit.coherence - theory)) < 0.02, sigma
        means.append(fit.coherence.mean())
    assert np.all(clean.coherence > 0.999)
    assert means[0] > 0.95 and means[0] > means[1] > means[2]


def test_welch_on_request_and_the_refusals():
    rec = _rec(0)
    with pytest.warns(DataWarning, match=r"a multisine with each axis on its own lines; Welch's SEs .*--spectrum auto"):
        assert fit_frf(rec, spectrum="welch").spectrum == "welch"
    with pytest.raises(DesignError, match="spectrum lines needs a multisine"):
        fit_frf(LinearSubject(K=K, B=B, M=M).simulate(stochastic(0.002, 10.0, 30.0, seed=1)), spectrum="lines")
    with pytest.raises(DesignError, match="'spectrum' parameter"):
        fit_frf(rec, spectrum="fft")
    one_period = LinearSubject(K=K, B=B, M=M).simulate(multisine(periods=1, seed=1))
    with pytest.raises(RecordingError, match="1 whole period"):
        fit_frf(one_period, spectrum="lines")
    assert fit_frf(one_period, segment=2.0).spectrum == "welch"  # 'auto' falls back


def _stripped(rec, *, phase=False, command=False):
    """The recording as a file without the protocol's metadata leaves it (a CSV of t, x, y, fx, fy)."""
    from protocols import Recording

    return Recording(t=rec.t, position=rec.position, force=rec.force, commanded=rec.commanded if command else None,
                     phase=rec.phase if phase else None, epoch=rec.epoch if phase else None,
                     metadata={k: v for k, v in rec.metadata.items() if k != "protocol"})


@pytest.mark.parametrize("phase, command", [(False, False), (True, False), (False, True)])
def test_a_multisine_that_lost_its_metadata_is_found_and_read_at_its_lines(phase, command):
    """Issue 30: a multisine in a file without its protocol's metadata was read by Welch, whose off-diagonal K
    and M then had z RMS 1.7-1.9. Its period, window and each axis's lines are found in the data
    (`ident.frequency.periodic`): the same lines and window as the metadata's, so K, B, M and their SEs are
    the metadata fit's exactly (3 records each); the description says the lines were found."""
    from ident.frequency.lines import multisine_lines
    from ident.frequency.periodic import detect_multisine

    for seed in range(3):
        rec = _rec(seed)
        bare = _stripped(rec, phase=phase, command=command)
        meta = multisine_lines(rec)
        lines, why = detect_multisine(bare)
        assert why == "" and lines is not None and lines["period"] == meta["period"]
        for a in meta["axes"]:
            assert np.allclose(lines[a], meta[a], rtol=0, atol=1e-9)
        want = fit_frf(rec, instrument="command" if command else "none")
        got = fit_frf(bare)
        assert got.spectrum == "lines" and "found in the data" in got.to_dict()["cov_type"]
        assert got.metadata["multisine_detected"]["period_s"] == 10.0
        for name in ("K", "B", "M", "K_se", "B_se", "M_se"):
            assert np.array_equal(getattr(got, name), getattr(want, name)), name
        assert got.param_df == want.param_df


def test_a_found_multisine_of_a_joint_and_of_space_is_calibrated():
    """The detection in 1-D and 3-D, at 500 Hz, 4 periods of 5 s, 1 N: the lines are the protocol's; the window,
    found where the record repeats itself, may start a few samples into the taper's end (26 of 750 here),
    so the fit is not bit for bit the metadata's. Over 30 records (1-D) each standardised error is within
    0.25 of the metadata fit's (measured: 0.20 at most), and they keep the lines' calibration: mean within
    0.35, RMS 0.8-1.2 for K, B and M (measured: means -0.05, +0.30, -0.07, RMS 1.07, 0.99, 1.09; B's +0.30 is
    the metadata fit's too, +0.23 over 100 records)."""
    from ident.frequency.lines import multisine_lines
    from ident.frequency.periodic import detect_multisine

    for dof in (1, 3):
        k, b, m = K[:1, :1] if dof == 1 else np.diag([300.0, 250.0, 200.0]), np.eye(dof) * 5.0, np.eye(dof)
        rec = LinearSubject(K=k, B=b, M=m, noise=Noise(1.0, 20e-6)).simulate(
            multisine(seed=1, dof=dof, period=5.0, periods=4, rate=500.0), seed=7)
        lines, why = detect_multisine(_stripped(rec))
        meta = multisine_lines(rec)
        assert why == "" and lines["window"][1] == 4 and abs(lines["window"][0] - 750) <= 30, lines["window"]
        for a in meta["axes"]:
            assert np.allclose(lines[a], meta[a], rtol=0, atol=1e-9), a
    z, z_meta = [], []
    for seed in range(30):
        rec = LinearSubject(K=K[:1, :1], B=B[:1, :1], M=M[:1, :1], noise=Noise(1.0, 20e-6)).simulate(
            multisine(seed=seed, dof=1, period=5.0, periods=4, rate=500.0), seed=200 + seed)
        for out, fit in ((z, fit_frf(_stripped(rec))), (z_meta, fit_frf(rec))):
            assert fit.spectrum == "lines"
            out.append([((getattr(fit, p) - t) / getattr(fit, f"{p}_se")).item()
                        for p, t in (("K", K[0, 0]), ("B", B[0, 0]), ("M", M[0, 0]))])
    z, z_meta = np.array(z), np.array(z_meta)
    assert np.max(np.abs(z - z_meta)) < 0.25, np.max(np.abs(z - z_meta))
    mean, rms = z.mean(axis=0), np.sqrt(np.mean(z**2, axis=0))
    assert np.all(np.abs(mean) < 0.35) and np.all((0.8 <= rms) & (rms <= 1.2)), (mean, rms)


def test_no_perturbation_that_does_not_repeat_is_taken_for_periodic():
    """The package's stochastic perturbations (Gaussian and PRBS, 2-30 Hz wide, 60 s), the independent generator's
    Butterworth-shaped noise and a multisine of one period: not periodic, and fitted by Welch without a warning
    (the suite turns warnings into errors). A periodic input that excites both axes on the same lines (the
    independent generator's 0.05 Hz multisine, 3 periods of 20 s) is not a multisine the lines can read; it is
    Welch's, without a warning: Welch's SEs hold there (z RMS 0.89-1.15 over 60 records at 0.2 N; on the
    package's own multisine, each axis on its own lines, 1.03-1.36, hence the warning when Welch is asked for)."""
    from ident.frequency.periodic import detect_multisine, periodic_input

    from . import spectra

    for kind in ("gaussian", "prbs"):
        for bw in (2.0, 10.0, 30.0):
            rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.2, 20e-6)).simulate(
                stochastic(seed=2, duration=60.0, bandwidth=bw, kind=kind), seed=7)
            assert periodic_input(rec) is None and periodic_input(_stripped(rec)) is None, (kind, bw)
    butter = spectra.record("butterworth", 0, duration=60.0)
    assert periodic_input(butter) is None and fit_frf(butter).spectrum == "welch"
    one = _stripped(LinearSubject(K=K, B=B, M=M).simulate(multisine(periods=1, seed=1)))
    assert periodic_input(one) is None and fit_frf(one, segment=2.0).spectrum == "welch"
    shared = spectra.record("multisine", 0, duration=60.0)
    found = periodic_input(shared)
    assert found is not None and found[0] == 20_000 and found[1][1] == 3
    lines, why = detect_multisine(shared)
    assert lines is None and "several axes at the same frequencies" in why
    assert fit_frf(shared).spectrum == "welch"
    with pytest.raises(DesignError, match="needs a multisine recording .*; it repeats every 20 s, but excites several"):
        fit_frf(shared, spectrum="lines")
    # sines of 1, 2.5 and 4 Hz repeat every 2 s; 60 s hold 29 multiples of it that correlate as well (a first
    # version took the best of them, 26 s)
    from protocols import Recording

    t = np.arange(60_000) / 1000.0
    x = np.column_stack([np.sin(2 * np.pi * t) + np.sin(5 * np.pi * t + 1), np.cos(2 * np.pi * t) + np.sin(8 * np.pi * t)])
    sines = Recording(t=t, position=0.002 * x, force=-0.002 * x @ K.T)
    assert periodic_input(sines)[0] == 2000


def test_a_logged_command_gives_the_exact_window():
    """From a logged command (no noise) the window is the one of whole periods whose pairs one period apart
    mismatch the least: exactly the full-strength periods on 20 records whose command has no offset (an
    independent review's generator had 5 of 60 fall back to Welch when the window was centred in the run
    where the record repeats: it began 30-64 ms into a fade, and the noise-free lines leaked). Measured: the
    centred window is 1-62 samples off on these records, on 16 of them more than 2."""
    from protocols import Recording
    from ident.frequency.periodic import periodic_input

    off = []
    for seed in range(20):
        sched = multisine(seed=seed, taper=0.7, baseline=0.6, rest=1.3)
        rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.2, 20e-6)).simulate(sched, seed=300 + seed)
        bare = Recording(t=rec.t, position=rec.position, force=rec.force, commanded=sched.displacement,
                         metadata={"source": "bare.csv"})
        n_per, (start, periods) = periodic_input(bare)
        assert n_per == 10_000 and periods == 3
        off.append(start - 1300)  # 0.6 s of baseline and 0.7 s of taper at 1 kHz
        fit = fit_frf(bare)
        assert fit.spectrum == "lines" and "found in the data" in fit.to_dict()["cov_type"]
    assert max(abs(o) for o in off) <= 1, off

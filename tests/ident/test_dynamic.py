import numpy as np
import pytest
from scipy import signal

from ident import fit_dynamic
from protocols import DataWarning, DesignError, Recording, RecordingError, multisine, ramp_and_hold
from synthetic import LinearSubject, Noise

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("dynamic")

K = np.array([[320.0, -40.0], [-20.0, 210.0]])
B = np.array([[8.0, 1.0], [1.0, 6.0]])
M = np.array([[1.5, -0.3], [-0.3, 1.1]])


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def colored(n, rms, seed, corner=5.0):
    rng = np.random.default_rng(seed)
    sos = signal.butter(1, corner, fs=1000.0, output="sos")
    e = signal.sosfilt(sos, rng.standard_normal((n, 2)), axis=0)
    return rms * e / e.std(axis=0)


@pytest.fixture(scope="module")
def multisine_rec():
    """A random-phase multisine (exact derivatives) with 0.2 N coloured force noise."""
    sched = multisine(rms=0.004, f_min=0.3, f_max=12.0, period=20.0, periods=5, seed=3)
    rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.0, 20e-6)).simulate(sched, seed=1)
    return Recording(t=rec.t, position=rec.position, force=rec.force + colored(rec.n_samples, 0.2, 0),
                     phase=rec.phase, metadata=rec.metadata)


def test_recovers_k_b_m_from_a_multisine(multisine_rec):
    fit = fit_dynamic(multisine_rec)
    assert _rel(fit.K, K) < 0.01
    assert _rel(fit.B, B) < 0.03
    assert _rel(fit.M, M) < 0.02
    for name, truth in (("K", K), ("B", B), ("M", M)):
        assert np.all(np.abs(getattr(fit, name) - truth) < 4 * getattr(fit, f"{name}_se")), name
    out = fit.to_dict()
    assert out["B"] is not None and out["M"] is not None and "HAC" in out["cov_type"]
    assert set(out) >= {"K_se", "B_se", "M_se"}


def test_noise_free_fit_is_unbiased():
    """No noise at all: what is left is the filter/differencing error, far below 0.5 %."""
    sched = multisine(rms=0.004, f_min=0.3, f_max=12.0, period=10.0, periods=2, seed=4)
    rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.0, 0.0)).simulate(sched, seed=0)
    fit = fit_dynamic(rec)
    assert _rel(fit.K, K) < 0.002 and _rel(fit.B, B) < 0.005 and _rel(fit.M, M) < 0.002


def test_intervals_and_curl_test_take_t_at_the_reported_df(multisine_rec):
    """The intervals are estimate -/+ t(0.975, df) SE and the curl test's p the two-sided t tail at the same df:
    with coloured noise the df is finite (the coverage tests cannot tell t from the normal there: where the df is
    small enough for them to differ, the t over-covers; `docs/validation.md`)."""
    from scipy import stats

    fit = fit_dynamic(multisine_rec)
    assert np.isfinite(fit.df) and 5 < fit.df < multisine_rec.n_samples
    q = stats.t.ppf(0.975, fit.df)
    ci = fit.conf_int(0.05)
    for name in ("K", "B", "M"):
        est, se = getattr(fit, name), getattr(fit, f"{name}_se")
        np.testing.assert_allclose(ci[name][..., 1] - est, q * se, rtol=1e-12)
        np.testing.assert_allclose(est - ci[name][..., 0], q * se, rtol=1e-12)
    p, _ = fit.curl_test(0.05)
    assert p == pytest.approx(2 * stats.t.sf(abs(fit.stiffness.curl / fit.curl_se), fit.df), rel=1e-9)


def test_constrained_agrees_when_the_constraints_are_inactive(multisine_rec):
    a = fit_dynamic(multisine_rec)
    b = fit_dynamic(multisine_rec, variant="constrained", symmetric_mass=False)
    np.testing.assert_allclose(b.params, a.params, rtol=1e-5, atol=1e-7 * np.abs(a.params).max())
    # imposing M = M^T (which the estimate meets only up to noise) moves it by less than its standard error
    c = fit_dynamic(multisine_rec, variant="constrained")
    assert np.all(np.abs(c.K - a.K) < a.K_se) and np.all(np.abs(c.M - a.M) < a.M_se)


def test_constrained_enforces_spring_like_parts():
    sched = multisine(rms=0.004, f_min=0.3, f_max=12.0, period=10.0, periods=2, seed=5)
    bad_m = np.array([[1.0, 0.0], [0.0, -0.05]])  # a slightly negative apparent mass: unphysical
    rec = LinearSubject(K=K, B=B, M=bad_m, noise=Noise(0.1, 20e-6)).simulate(sched, seed=2)
    from protocols import DataWarning

    with pytest.warns(DataWarning, match="would bias Mxx"):  # the constrained fit is not instrumented
        fit = fit_dynamic(rec, variant="constrained")
    assert np.linalg.eigvalsh(fit.M).min() > -1e-6 and np.allclose(fit.M, fit.M.T)
    assert np.linalg.eigvalsh(fit.stiffness.Ks).min() > 0


def test_robust_resists_force_spikes(multisine_rec):
    rng = np.random.default_rng(7)
    force = multisine_rec.force.copy()
    spikes = rng.choice(force.shape[0], size=force.shape[0] // 100, replace=False)
    force[spikes] += rng.choice([-1.0, 1.0], (spikes.size, 2)) * 40.0
    spiky = Recording(t=multisine_rec.t, position=multisine_rec.position, force=force, phase=multisine_rec.phase)
    ls, rob = fit_dynamic(spiky), fit_dynamic(spiky, variant="robust")
    assert _rel(rob.K, K) < 0.02
    assert _rel(ls.K, K) > 1.5 * _rel(rob.K, K)


def test_step_perturbations_also_work():
    rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.1, 20e-6)).simulate(ramp_and_hold(seed=2), seed=3)
    fit = fit_dynamic(rec)
    assert _rel(fit.K, K) < 0.02


def test_delay_is_recovered_only_when_given():
    sched = multisine(rms=0.004, f_min=0.3, f_max=12.0, period=10.0, periods=2, seed=6)
    rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.0, 0.0)).simulate(sched, seed=0)
    lag = 5
    delayed = Recording(t=rec.t[:-lag], position=rec.position[:-lag], force=rec.force[lag:])
    # misaligned by 5 samples (here the force leads): the fit is off, and says by how much (ident.lag)
    with pytest.warns(DataWarning, match=r"the force leads the position by 5\.0 ms .*--delay -0\.0050"):
        assert _rel(fit_dynamic(delayed, delay=0.0).K, K) > 0.01
    with pytest.warns(DataWarning, match="leads the position"):
        aligned = fit_dynamic(Recording(t=rec.t[:-lag], position=rec.position[:-lag], force=rec.force[lag:]),
                              delay=0.0)
    # shifting the force back by the delay restores the fit
    back = fit_dynamic(Recording(t=rec.t, position=rec.position, force=np.vstack([np.zeros((lag, 2)), rec.force[:-lag]])),
                       delay=lag / 1000.0)
    assert _rel(back.K, K) < 0.002 < _rel(aligned.K, K)


def test_one_axis_perturbation_is_rank_deficient():
    sched = multisine(rms=0.004, period=5.0, periods=1, seed=1)
    pos = np.column_stack([sched.displacement[:, 0], np.zeros(sched.t.size)])
    only_x = Recording(t=sched.t, position=pos,
                       force=-pos @ K.T + 0.1 * np.random.default_rng(0).standard_normal((sched.t.size, 2)))
    with pytest.raises(DesignError, match="moves along one line only"):
        fit_dynamic(only_x)


@pytest.mark.parametrize("method", ["static", "dynamic", "kalman"])
def test_motion_along_one_line_with_encoder_noise_is_refused(method):
    """Motion along x plus 20 um of encoder noise on both axes: the y column of K is not identified
    (the dynamic fit returned Kyy = -758 +/- 607 against 246, exit 0); every method refuses it."""
    from ident import fit_kalman, fit_static
    from protocols import stochastic

    rng = np.random.default_rng(3)
    # static: 2 directions (0 and 180 deg) x 4; the others: a stochastic x, no y
    sched = stochastic(rms=0.003, bandwidth=8.0, duration=10.0, seed=2) if method != "static" else \
        ramp_and_hold(directions=2, repetitions=4, seed=0)
    d = np.column_stack([sched.displacement[:, 0], np.zeros(sched.t.size)])
    pos = d + rng.normal(0.0, 20e-6, d.shape)
    force = -d @ K.T + 0.1 * rng.standard_normal(d.shape)
    rec = Recording(t=sched.t, position=pos, force=force, epoch=sched.epoch, phase=sched.phase)
    fit = {"static": fit_static, "dynamic": fit_dynamic, "kalman": fit_kalman}[method]
    with pytest.raises(DesignError, match=r"moves along one line only \(direction 0 deg.*perturb in at least two"):
        fit(rec)


def test_to_frame_has_the_batch_columns(multisine_rec):
    row = fit_dynamic(multisine_rec).to_frame()
    assert len(row) == 1
    for col in ("Kxx", "Kxy_se", "Bxx", "Myy_se", "curl_p", "antisym_ratio", "shape", "orientation_deg"):
        assert col in row.columns


def test_recovers_the_arm_subject():
    """The arm's linearisation: K = J^-T R J^-1, B likewise, M = W^-1; second-order effects grow with amplitude."""
    from synthetic import ArmSubject

    sched = multisine(rms=0.002, f_min=0.3, f_max=10.0, period=10.0, periods=1, seed=1)
    rec = ArmSubject().simulate(sched, seed=2)
    fit = fit_dynamic(rec)
    truth = rec.metadata["truth"]
    assert _rel(fit.K, np.array(truth["K"])) < 0.04
    assert _rel(fit.B, np.array(truth["B"])) < 0.03
    assert _rel(fit.M, np.array(truth["M"])) < 0.02
    assert np.all(np.abs(fit.K - np.array(truth["K"])) < 3 * fit.K_se)


def _stochastic_fits(n, *, bandwidth=None, encoder=0.0, cutoff=30.0, instrument="auto", duration=20.0):
    from protocols import stochastic

    out = []
    for s in range(n):
        rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.2, encoder, bandwidth)).simulate(
            stochastic(0.002, 10.0, duration, seed=s), seed=s + 7)
        out.append(fit_dynamic(rec, cutoff=cutoff, instrument=instrument))
    return out


def _z(fits, name, truth):
    return np.array([(getattr(f, name) - truth) / getattr(f, f"{name}_se") for f in fits])


@pytest.mark.parametrize("instrument", ["command", "none"])
def test_encoder_noise_does_not_bias_k_b_m_at_a_60_hz_cutoff(instrument):
    """20 um encoder noise, cutoff 60 Hz, 100 seeds: the mean standardised error of every entry is under
    0.5 SE (uncorrected least squares: M off by about 5 %, several SE). 'command': the commanded
    displacement instruments the measured one; 'none': the errors-in-variables correction, whose SEs
    carry the correction's own fourth-moment and noise-level terms (without them Kxx's z had SD 1.4-1.5,
    and 40 seeds could not tell its Kyx bias, -0.3 SE, from 0.5)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # 'none' warns that the correction was needed
        fits = _stochastic_fits(100, encoder=20e-6, cutoff=60.0, instrument=instrument)
    assert fits[0].instrument == instrument
    for name, truth in (("K", K), ("B", B), ("M", M)):
        z = _z(fits, name, truth)
        bias, rms = z.mean(axis=0), np.sqrt(np.mean(z**2))
        assert np.all(np.abs(bias) < 0.5), (name, bias)
        assert 0.9 <= rms <= 1.1, (name, rms)
    if instrument == "none":
        assert fits[0].encoder_noise_m[0] == pytest.approx(20e-6, rel=0.1)


def test_conditional_hac_keeps_every_direction_under_differentiated_encoder_noise():
    """A record (seed 162 of the calibration benchmark, no command, 60 Hz corner) whose residual's oscillating
    autocorrelation, cut at the automatic 22 lags, left the conditional meat singular: Bxx's SE came out 0
    (z = -inf). The lag count is now doubled until the estimate is positive semi-definite; every SE is
    within a factor 3 of its row's typical value."""
    import warnings

    from protocols import stochastic

    rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.2, 20e-6)).simulate(stochastic(0.002, 10.0, 20.0, seed=162),
                                                                         seed=169)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # it warns that the errors-in-variables correction was needed
        fit = fit_dynamic(rec, instrument="none", cutoff=60.0)
    for name in "KBM":
        se = getattr(fit, f"{name}_se")
        assert np.all(se > np.median(se) / 3), (name, se)


def test_uncorrected_encoder_noise_warns_with_the_bias_in_se():
    from protocols import DataWarning, stochastic

    rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.2, 20e-6)).simulate(stochastic(0.002, 10.0, 100.0, seed=1), seed=2)
    with pytest.warns(DataWarning, match=r"would bias [KBM][xy][xy] by \d+\.\d SE at a 60 Hz cutoff; the estimate is corrected"):
        fit = fit_dynamic(rec, cutoff=60.0, instrument="none")
    assert fit.to_dict()["instrument"] == "none" and "errors-in-variables" in fit.cov_type


def test_instrumented_fit_filters_at_the_commands_band():
    """0.4 N of force noise on x, 0.05 N on y, 8 Hz perturbation, 20 um encoder noise, 30 records: each force
    row's standardised K errors have RMS 0.75-1.25. At the default 30 Hz corner the encoder noise above the
    command's band dominated row y's residual (0.11 N against 0.015 N of force noise) and the HAC overstated
    its long-run variance: RMS 0.3. The corner used is the command's band, in the JSON."""
    import sys
    from pathlib import Path

    from ident.kinematics import instrument_band

    sys.path.insert(0, str(Path(__file__).parent))
    from kalman_cases import recording

    z, corners = [], []
    for seed in range(30):
        rec, subject = recording("anisotropic", seed, 20.0)
        fit = fit_dynamic(rec)
        z.append((fit.K - subject.K) / fit.K_se)
        corners.append(fit.to_dict()["cutoff_hz"])
        assert corners[-1] == pytest.approx(instrument_band(rec.commanded, rec.rate))
    rms = np.sqrt(np.mean(np.array(z) ** 2, axis=(0, 2)))
    assert np.all((0.75 <= rms) & (rms <= 1.25)), rms
    assert 9.0 < np.median(corners) < 14.0  # 99 % of an 8 Hz Gaussian command's acceleration power


@pytest.mark.parametrize("bandwidth, encoder", [(None, 0.0), (5.0, 0.0), (1.0, 20e-6)])
def test_hac_intervals_cover_under_coloured_force_noise(bandwidth, encoder):
    """White, 5 Hz and 1 Hz coloured force noise (the last with 20 um encoder noise), 20 s records, 120 seeds,
    the command as instrument: the 95 % intervals of K, B and M cover 0.92-0.975 and the standardised errors
    have an SD of 0.9-1.12. The prewhitened HAC of the scores that this fit used before covered K 0.98-0.99
    with an SD of 0.72-0.89 here (conservative); an iid covariance covers about 0.5."""
    fits = _stochastic_fits(120, bandwidth=bandwidth, encoder=encoder)
    for name, truth in (("K", K), ("B", B), ("M", M)):
        cover = np.mean([(f.conf_int()[name][..., 0] <= truth) & (truth <= f.conf_int()[name][..., 1]) for f in fits])
        sd = np.std(_z(fits, name, truth))
        assert 0.92 <= cover <= 0.975 and 0.9 <= sd <= 1.12, (name, cover, sd)
    assert "conditional on the instruments" in fits[0].cov_type and 50 < fits[0].df < np.inf


def test_too_short_a_record_is_refused_with_the_minimum():
    from protocols import stochastic

    rec = LinearSubject(K=K, B=B, M=M).simulate(stochastic(0.002, 10.0, 0.5, baseline=0.2, rest=0.2, seed=1))
    with pytest.raises(RecordingError, match="needs at least 350"):
        fit_dynamic(rec)


@pytest.mark.parametrize("kind", ["gaussian", "prbs"])
def test_noise_free_stochastic_fit_matches_the_truth(kind):
    from protocols import stochastic

    rec = LinearSubject(K=K, B=B, M=M, noise=Noise(0.0, 0.0)).simulate(stochastic(0.002, 10.0, 20.0, kind=kind, seed=3))
    fit = fit_dynamic(rec)
    for name, truth in (("K", K), ("B", B), ("M", M)):
        assert np.max(np.abs(getattr(fit, name) - truth)) < 1e-4 * np.max(np.abs(truth)), name

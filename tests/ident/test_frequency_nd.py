"""The frequency family (Welch and multisine-line frequency responses, the two-sided impulse response) in one
coordinate (a joint: N m/rad, like an ankle) and in space (3 x 3): recovery of K, B, M on noise-free
records, the calibration of the standard errors and of the 3-D curl's covariance over seeded repeats, and the
JSON and summaries of each number of coordinates."""

import dataclasses
import json

import numpy as np
import pytest
from scipy import stats

from ident import fit_frf, fit_irf, remove_handle_mass, subtract_calibration
from ident.stiffness import curl_of
from protocols import multisine, stochastic
from synthetic import LinearSubject, Noise

#: An ankle: K in N m/rad, B in N m s/rad, M (an inertia) in kg m^2; perturbed by 0.02 rad RMS.
K1, B1, M1 = np.array([[150.0]]), np.array([[1.5]]), np.array([[0.02]])
#: A hand in space, with a curl (15, -30, 40) N/m; perturbed by 2 mm RMS per axis.
K3 = np.array([[400.0, 20.0, -30.0], [60.0, 300.0, 10.0], [0.0, 25.0, 250.0]])
B3 = np.diag([8.0, 6.0, 5.0]) + 0.5 * (1.0 - np.eye(3))
M3 = np.diag([2.0, 1.5, 1.0]) + 0.1 * (1.0 - np.eye(3))
CASES = {1: (K1, B1, M1, "joint", 0.02), 3: (K3, B3, M3, "endpoint", 0.002)}


def _subject(d, noise):
    K, B, M, coords, _ = CASES[d]
    return LinearSubject(K=K, B=B, M=M, coordinates=coords, noise=noise)


def _schedule(d, kind, seed, duration):
    rms = CASES[d][4]
    if kind == "lines":
        return multisine(rms, period=duration / 3, periods=3, seed=seed, dof=d)
    return stochastic(rms, 10.0, duration, seed=seed, dof=d)


def _fit(kind, rec, **options):
    if kind == "irf":
        return fit_irf(rec, **options)
    return fit_frf(rec, spectrum="lines" if kind == "lines" else "welch", **options)


def _rel(est, truth):
    return float(np.linalg.norm(est - truth) / np.linalg.norm(truth))


@pytest.mark.parametrize("d", [1, 3])
@pytest.mark.parametrize("kind", ["welch", "lines", "irf"])
def test_noise_free_recovery(d, kind):
    """Noise-free 60 s records: K within 3 % (relative Frobenius error) by every method, and B and M close.
    Measured: the lines and the IRF exact to 1e-6 or better; Welch K 0.04 % (1-D) and 1.3 % (3-D), its
    window's smoothing leaving B 0.1 % and 2.8 %, M 0.4 % and 0.4 %."""
    K, B, M, coords, _ = CASES[d]
    rec = _subject(d, Noise(0.0, 0.0)).simulate(_schedule(d, kind, 1, 60.0), seed=2)
    fit = _fit(kind, rec)
    assert fit.K.shape == fit.B.shape == fit.M.shape == fit.K_se.shape == (d, d)
    assert _rel(fit.K, K) < 0.03, _rel(fit.K, K)
    assert _rel(fit.B, B) < 0.05 and _rel(fit.M, M) < 0.03, (_rel(fit.B, B), _rel(fit.M, M))
    if kind == "irf":
        assert fit.h.shape == (fit.lags_s.size, d, d) and fit.vaf > 99.9
        # K (fitted to the IRF's response in the command's band) is also h's area, Z(0), to the IRF's accuracy
        np.testing.assert_allclose(fit.h.sum(axis=0) / fit.rate, fit.K, rtol=1e-4, atol=1e-4 * np.abs(K).max())
    else:
        assert fit.spectrum == kind
        n_f = fit.frequencies_hz.size
        assert fit.impedance.shape == fit.impedance_var.shape == (n_f, d, d) and fit.coherence.shape == (n_f, d)
        sel = (fit.frequencies_hz >= 1.0) & (fit.frequencies_hz <= 8.0)
        assert np.median(fit.coherence[sel]) > 0.99 and fit.vaf > 99.0
        if kind == "lines":  # each column at its own lines: exact
            assert _rel(fit.K, K) < 1e-9 and _rel(fit.M, M) < 1e-9


def test_one_coordinate_coherence_is_the_ordinary_coherence():
    """In 1-D the multiple coherence of the torque with the angle is |G_df|^2 / (G_dd G_ff) (scipy's)."""
    from scipy import signal

    rec = _subject(1, Noise(1.0, 20e-6)).simulate(_schedule(1, "welch", 3, 60.0), seed=4)
    fit = fit_frf(rec, instrument="none")
    f, coh = signal.coherence(rec.position[:, 0], rec.force[:, 0], fs=rec.rate, nperseg=4000, detrend="constant")
    np.testing.assert_allclose(fit.frequencies_hz, f[1:])
    np.testing.assert_allclose(fit.coherence[:, 0], coh[1:], atol=1e-10)


#: White force noise per axis in the repeat studies, N m for the joint and N in space: unequal in space, so
#: that the rows' SEs, and the curl's components', differ (0.2 N on every axis made them all alike).
FORCE_NOISE = {1: (0.2,), 3: (0.1, 0.3, 0.6)}


def _noisy(rec, d, seed):
    """The record with `FORCE_NOISE` added to its force."""
    noise = np.random.default_rng(seed).standard_normal(rec.force.shape) * np.array(FORCE_NOISE[d])
    return dataclasses.replace(rec, force=rec.force + noise)


def _study(d, kind, seeds, duration, *, schedules=None, **options):
    """Standardised errors of K, B, M and the Wald statistic of the curl at its truth over seeded records
    (`FORCE_NOISE`, and 20 um or urad of encoder noise). `schedules`: that many perturbation realisations,
    cycled (the lines' estimate is conditional on the schedule; Welch's leakage is not)."""
    K, B, M, _, _ = CASES[d]
    subject = _subject(d, Noise(0.0, 20e-6))
    n_sched = schedules or len(seeds)
    scheds = [_schedule(d, kind, s, duration) for s in range(n_sched)]
    z = {name: [] for name in "KBM"}
    wald, curl_z, df = [], [], []
    for i, seed in enumerate(seeds):
        rec = _noisy(subject.simulate(scheds[i % n_sched], seed=1000 + seed), d, 2000 + seed)
        fit = _fit(kind, rec, **options)
        for name, truth in (("K", K), ("B", B), ("M", M)):
            z[name].append((getattr(fit, name) - truth) / getattr(fit, f"{name}_se"))
        if d == 3:
            err = fit.stiffness.curl - curl_of(K)
            wald.append(float(err @ np.linalg.solve(fit.curl_cov, err)) / 3)
            curl_z.append(err / fit.curl_se)
            df.append(fit.test_df)
    out = {name: np.array(v) for name, v in z.items()}
    out.update(wald=np.array(wald), curl_z=np.array(curl_z), df=np.array(df))
    return out


def _rms(z):
    return float(np.sqrt(np.mean(np.square(z))))


def _check(out, *, k_band=(0.8, 1.25), bm_band=(0.7, 1.45), curl_band=(0.8, 1.25), component_band=(0.65, 1.45),
           wald_band=(0.6, 1.5)):
    """K's standardised errors have RMS within `k_band` (an SE 1.5 times too large or too small falls outside:
    the measured RMS lies within 0.84-1.19), B's and M's within the looser `bm_band`; in 3-D the curl's
    components' (against their SEs from `curl_cov`) within `curl_band` all together and `component_band` each
    (`FORCE_NOISE` makes their SEs differ by up to 2.1 times, so a covariance whose components are out of order
    fails), and the Wald statistic at the truth, W / 3 ~ F(3, df), has a mean within `wald_band` and exceeds the
    F quantile in at most 15 % of the records (the joint test's size at 5 %)."""
    assert k_band[0] <= _rms(out["K"]) <= k_band[1], _rms(out["K"])
    for name in "BM":
        assert bm_band[0] <= _rms(out[name]) <= bm_band[1], (name, _rms(out[name]))
    if out["wald"].size:
        assert curl_band[0] <= _rms(out["curl_z"]) <= curl_band[1], _rms(out["curl_z"])
        per = np.sqrt(np.mean(out["curl_z"] ** 2, axis=0))
        assert np.all((component_band[0] <= per) & (per <= component_band[1])), per
        assert wald_band[0] <= out["wald"].mean() <= wald_band[1], out["wald"].mean()
        size = np.mean(out["wald"] > stats.f.ppf(0.95, 3, out["df"]))
        assert size <= 0.15, size


def test_welch_standard_errors_are_calibrated_for_a_joint():
    """80 records of 30 s (0.2 N m of torque noise): RMS of K's standardised errors 1.18 (B 1.08, M 1.10; 1.17,
    1.15, 1.10 while B's SE was scaled by its 12-df residual variance; 1.08, 1.11, 1.11 before the leakage terms
    were exact)."""
    _check(_study(1, "welch", range(80), 30.0))


def test_welch_standard_errors_and_the_curl_covariance_are_calibrated_in_space():
    """40 records of 30 s: RMS of the 9 K entries' standardised errors 1.04 (B 0.97, M 1.09), the curl's
    components' 1.05 (0.85, 1.10, 1.16), W / 3 at the truth mean 1.09. Before the window's leakage was
    modelled exactly, the residual power counted it as noise and inflated the SEs of the row with the least
    force noise: the curl's RMS was 0.81 (0.70, 0.91, 0.79) and W / 3's mean 0.65; the bands stay as wide."""
    _check(_study(3, "welch", range(40), 30.0), curl_band=(0.6, 1.25), component_band=(0.55, 1.45),
           wald_band=(0.45, 1.5))


def test_line_standard_errors_are_calibrated_for_a_joint():
    """40 records of 3 periods of 10 s on 8 multisines: RMS of K's standardised errors 1.10 (B 0.94, M 1.16;
    0.99, 0.93 and 1.02 over 120 records of 0.2 N m on their own multisines)."""
    _check(_study(1, "lines", range(40), 30.0, schedules=8))


def test_line_standard_errors_and_the_curl_covariance_are_calibrated_in_space():
    """40 records of 3 periods of 10 s on 8 multisines (each axis on every third harmonic): RMS of K's
    standardised errors 1.05 (B 1.06, M 1.04), the curl's 1.06 (1.05, 0.95, 1.16), W / 3 at the truth mean
    1.12 and above its 95 % quantile in 4 of 40 (on a symmetric K the joint test rejected in 18 of 200
    records: the lines' SEs run a few per cent short, as in the plane)."""
    _check(_study(3, "lines", range(40), 30.0, schedules=8))


def test_irf_standard_errors_are_calibrated_for_a_joint():
    """60 records of 30 s, instrumented by the command: RMS of K's standardised errors 0.99 (B 1.28). M's SEs
    run short for this ankle, whose resonance (14 Hz) lies above the 10 Hz perturbation: RMS 1.17 here, 1.41
    and 1.33 (at 60 s) with 0.2 N m from the subject's own noise, where a 1-D arm-like K = 300 N/m, M = 1.5 kg
    gave 1.08, and the plane and space 1.0."""
    _check(_study(1, "irf", range(60), 30.0), bm_band=(0.7, 1.6))


def test_irf_standard_errors_and_the_curl_covariance_are_calibrated_in_space():
    """40 records of 30 s, instrumented: RMS of K's standardised errors 1.03 (B 1.01, M 1.01), the curl's
    (its full covariance from the IRF's) 1.03 (0.89, 1.11, 1.07), W / 3 at the truth mean 1.08 and above its
    95 % quantile in 2 of 40."""
    _check(_study(3, "irf", range(40), 30.0))


def test_irf_joint_curl_test_has_its_size_in_space():
    """A symmetric K in space, 100 records of 20 s: the joint F(3, df) test of Ka = 0 at alpha = 0.05 rejects
    in 4 (measured; 0.01-0.10 allowed, Binomial(100, 0.05) is outside that with probability 0.05)."""
    Ks = (K3 + K3.T) / 2
    subject = LinearSubject(K=Ks, B=B3, M=M3, noise=Noise(0.2, 20e-6))
    p = np.array([fit_irf(subject.simulate(_schedule(3, "irf", seed, 20.0), seed=5000 + seed)).curl_test()[0]
                  for seed in range(100)])
    assert 0.01 <= np.mean(p < 0.05) <= 0.10, np.mean(p < 0.05)


@pytest.mark.parametrize("kind", ["welch", "irf"])
def test_json_by_number_of_coordinates(kind):
    """A joint's JSON has dof 1, coordinates 'joint' and no curl, ellipse or flag; in space the curl is a
    3-vector with 3 SEs and a 3 x 2 CI, its p the joint test's, and the ellipsoid is there."""
    one = _fit(kind, _subject(1, Noise(0.2, 20e-6)).simulate(_schedule(1, kind, 5, 30.0), seed=6)).to_dict()
    json.dumps(one)
    assert one["dof"] == 1 and one["coordinates"] == "joint" and one["method"] == {"welch": "frf"}.get(kind, kind)
    assert not {"curl", "curl_se", "curl_ci", "curl_p", "curl_df", "ka", "ellipse", "heteronymous_feedback"} & set(one)
    assert np.shape(one["K"]) == np.shape(one["B_se"]) == np.shape(one["M_se"]) == (1, 1) and one["df"] > 0
    three = _fit(kind, _subject(3, Noise(0.2, 20e-6)).simulate(_schedule(3, kind, 5, 30.0), seed=6)).to_dict()
    json.dumps(three)
    assert three["dof"] == 3 and three["coordinates"] == "endpoint"
    assert np.shape(three["curl"]) == np.shape(three["curl_se"]) == (3,) and np.shape(three["curl_ci"]) == (3, 2)
    assert 0 <= three["curl_p"] <= 1 and three["curl_p"] < 1e-6  # the curl (15, -30, 40) N/m is plain
    assert {"ellipsoid", "heteronymous_feedback", "curl_df"} <= set(three) and "ellipse" not in three
    lo, hi = np.array(three["curl_ci"]).T
    assert np.all((lo < curl_of(K3)) & (curl_of(K3) < hi)), (lo, hi)
    if kind == "welch":
        assert np.shape(one["coherence"])[1] == 1 and np.shape(three["coherence"])[1] == 3
        assert np.shape(three["impedance"]["re"])[1:] == (3, 3)
    else:
        assert np.shape(three["irf"])[1:] == (3, 3)


def test_summaries_speak_the_coordinates():
    """A joint's summaries are in N m/rad, N m s/rad and kg m^2, name one coherence range and no curl test; in
    space each force row's coherence, the ellipsoid and the joint test of Ka = 0."""
    rec1 = _subject(1, Noise(0.2, 20e-6)).simulate(_schedule(1, "welch", 7, 30.0), seed=8)
    rec3 = _subject(3, Noise(0.2, 20e-6)).simulate(_schedule(3, "welch", 7, 30.0), seed=8)
    for fit in (fit_frf(rec1), fit_irf(rec1)):
        text = fit.summary()
        assert "Stiffness K (N m/rad)" in text and "Viscosity B (N m s/rad)" in text and "Inertia M (kg m^2)" in text
        assert "N/m" not in text.replace("N m/rad", "") and "One coordinate: no curl to test" in text
        assert "Curl part" not in text and "Heteronymous" not in text
    import re

    assert re.search(r"^coherence in the band \d\.\d\d-\d\.\d\d$", fit_frf(rec1).summary(), re.M)
    for fit in (fit_frf(rec3), fit_irf(rec3)):
        text = fit.summary()
        assert "Stiffness K (N/m)" in text and "Mass M (kg)" in text and "Kzy" in text and "N m" not in text
        assert "joint test of Ka = 0 (3 df)" in text and "principal stiffnesses" in text
    assert re.search(r"^coherence in the band: x \d\.\d\d-\d\.\d\d, y \d\.\d\d-\d\.\d\d, z \d\.\d\d-\d\.\d\d$",
                     fit_frf(rec3).summary(), re.M)


@pytest.mark.parametrize("d", [1, 3])
@pytest.mark.parametrize("kind", ["welch", "lines", "irf"])
def test_handle_mass_and_calibration_in_n_d(d, kind):
    """M loses mass * I_d (and Z gains w^2 m I_d); an empty-handle calibration subtracts K, B, M, adds the
    variances (the curl's covariance too) and keeps the test's df positive."""
    K, B, M, _, _ = CASES[d]
    rec = _subject(d, Noise(0.2, 20e-6)).simulate(_schedule(d, kind, 9, 30.0), seed=10)
    fit = _fit(kind, rec)
    hand = remove_handle_mass(fit, 0.01)
    np.testing.assert_allclose(hand.M, fit.M - 0.01 * np.eye(d))
    np.testing.assert_array_equal(hand.K, fit.K)
    if kind != "irf":
        w2 = (2 * np.pi * fit.frequencies_hz) ** 2
        np.testing.assert_allclose(hand.impedance - fit.impedance, w2[:, None, None] * 0.01 * np.eye(d))
    empty = _fit(kind, LinearSubject(K=0.1 * K, B=0.1 * B, M=0.1 * M, coordinates=CASES[d][3],
                                     noise=Noise(0.2, 20e-6)).simulate(_schedule(d, kind, 11, 30.0), seed=12))
    net = subtract_calibration(fit, empty)
    np.testing.assert_allclose(net.K, fit.K - empty.K)
    np.testing.assert_allclose(net.K_se, np.hypot(fit.K_se, empty.K_se))
    assert net.test_df > 0
    if d == 1:
        assert net.curl_cov is None and net.curl_se is None and net.curl_test() == (None, None)
    else:
        np.testing.assert_allclose(net.curl_cov, fit.curl_cov + empty.curl_cov)
        assert net.curl_test()[1].shape == (3, 2)
    json.dumps(net.to_dict())

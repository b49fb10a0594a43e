"""Static inference: calibration of the curl test and CIs, the nested F-test, bootstrap, PD, TLS and Huber."""

import numpy as np
import pytest

from ident import fit_static
from ident.static_variants import bootstrap_ls, fit_tls
from protocols import Recording, ramp_and_hold
from synthetic import LinearSubject, Noise

KS = np.array([[320.0, -45.0], [-45.0, 210.0]])
FAST = ramp_and_hold(directions=8, repetitions=3, seed=0)


@pytest.fixture(scope="module")
def null_fits():
    """400 symmetric subjects through a 24-epoch protocol."""
    subject = LinearSubject(K=KS, B=np.eye(2) * 5, M=np.eye(2), noise=Noise(0.1, 20e-6))
    return [fit_static(subject.simulate(FAST, seed=s)) for s in range(400)]


def test_curl_test_rejects_at_about_alpha(null_fits):
    rate = np.mean([f.curl_test(0.05)[0] < 0.05 for f in null_fits])
    assert 0.03 <= rate <= 0.075


def test_95_percent_intervals_cover_about_95_percent(null_fits):
    cover = np.mean([(f.conf_int(0.05)[..., 0] <= KS) & (KS <= f.conf_int(0.05)[..., 1]) for f in null_fits], axis=0)
    assert np.all((0.92 <= cover) & (cover <= 0.98)), cover
    curl_cover = np.mean([f.curl_test(0.05)[1][0] <= 0.0 <= f.curl_test(0.05)[1][1] for f in null_fits])
    assert 0.925 <= curl_cover <= 0.97


def test_f_test_is_the_t_test(null_fits):
    for f in null_fits[:20]:
        stat, p = f.curl_f_test()
        t = f.curl / f.curl_se
        assert stat == pytest.approx(t * t, rel=1e-9)
        assert p == pytest.approx(f.curl_test()[0], rel=1e-9)


def test_bootstrap_ci_matches_the_t_interval():
    subject = LinearSubject(K=KS + [[0, 8], [-8, 0]], noise=Noise(0.1, 20e-6))
    fit = fit_static(subject.simulate(ramp_and_hold(seed=3), seed=4))
    lo, hi = fit.curl_bootstrap_ci(n_boot=2000, seed=1)
    _, (tlo, thi) = fit.curl_test()
    assert lo < fit.curl < hi
    assert (hi - lo) == pytest.approx(thi - tlo, rel=0.3)
    assert fit.curl_bootstrap_ci(seed=1) == (lo, hi)  # seeded


def test_pd_fit_agrees_when_already_spring_like_and_projects_otherwise():
    rec = LinearSubject(K=KS, noise=Noise(0.1, 20e-6)).simulate(FAST, seed=5)
    np.testing.assert_allclose(fit_static(rec, variant="pd").K, fit_static(rec).K, rtol=1e-5, atol=1e-4)
    unstable = np.array([[150.0, 0.0], [0.0, -3.0]])  # a direction with negative stiffness
    rec2 = LinearSubject(K=unstable, noise=Noise(0.1, 20e-6)).simulate(FAST, seed=6)
    assert np.linalg.eigvalsh(fit_static(rec2).stiffness.Ks).min() < -1.0
    assert np.linalg.eigvalsh(fit_static(rec2, variant="pd").stiffness.Ks).min() > -1e-6


def test_tls_removes_the_attenuation_of_noisy_displacements():
    """Epoch means with displacement noise: least squares shrinks K (regression dilution), TLS does not."""
    rng = np.random.default_rng(0)
    angles = np.radians(np.arange(0, 360, 45))
    d_true = np.tile(0.004 * np.column_stack([np.cos(angles), np.sin(angles)]), (5, 1))
    sd_d, sd_f = np.array([1.5e-3, 1.5e-3]), np.array([0.2, 0.2])
    ls, tls = [], []
    for _ in range(200):
        d = d_true + sd_d * rng.standard_normal(d_true.shape)
        f = -d_true @ KS.T + sd_f * rng.standard_normal(d_true.shape)
        ls.append(np.linalg.lstsq(d, -f, rcond=None)[0].T)
        tls.append(fit_tls(d, f, sd_d, sd_f, n_boot=0)[0])
    bias_ls = np.mean(ls, axis=0) - KS
    bias_tls = np.mean(tls, axis=0) - KS
    assert abs(bias_ls[0, 0]) > 0.08 * KS[0, 0]  # attenuated by about sd^2 / (sd^2 + var d)
    assert abs(bias_tls[0, 0]) < 0.03 * KS[0, 0]
    assert abs(bias_tls[1, 1]) < 0.03 * KS[1, 1]


def test_huber_resists_voluntary_pushes():
    """3 of 40 epochs carry a 5 N push during the hold."""
    sched = ramp_and_hold(seed=8)
    rec = LinearSubject(K=KS, B=np.eye(2) * 5, M=np.eye(2), noise=Noise(0.1, 20e-6)).simulate(sched, seed=9)
    force = rec.force.copy()
    for e in sched.epochs[5:40:14]:
        hold = (rec.t >= e.hold_start) & (rec.t <= e.hold_end)
        force[hold] += [5.0, -2.0]
    pushed = Recording(t=rec.t, position=rec.position, force=force, phase=rec.phase, metadata=rec.metadata)
    ls, hub = fit_static(pushed), fit_static(pushed, variant="huber")
    err = lambda k: np.linalg.norm(k - KS) / np.linalg.norm(KS)  # noqa: E731
    assert err(hub.K) < 0.05
    assert err(ls.K) > 2 * err(hub.K)
    assert np.sum(hub.weights < 0.5) == 3


def test_bootstrap_ls_is_the_least_squares_fit_of_each_resample():
    rng = np.random.default_rng(1)
    d = rng.standard_normal((12, 2))
    f = -d @ KS.T + 0.1 * rng.standard_normal((12, 2))
    kb = bootstrap_ls(d, f, 5, seed=2)
    idx = np.random.default_rng(2).integers(0, 12, (5, 12))
    for k, i in zip(kb, idx):
        np.testing.assert_allclose(k, np.linalg.lstsq(d[i], -f[i], rcond=None)[0].T, rtol=1e-9)

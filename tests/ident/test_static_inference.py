"""Static inference: calibration of the curl test and CIs (robust and classical), the nested F-test,
bootstrap, PD, TLS and Huber. The bounds are two-sided and tight enough that a plausible wrong formula
fails (see each test); the >= 2000-fit version is `tests/benchmarks/bench_calibration.py`."""

import numpy as np
import pytest

from ident import fit_static
from ident.robust import cr2_cov
from ident.static.variants import bootstrap_ls, fit_tls
from protocols import DataWarning, Recording, ramp_and_hold
from synthetic import LinearSubject, Noise
from tests.ident import calibration as cal

KS = np.array([[320.0, -45.0], [-45.0, 210.0]])
FAST = ramp_and_hold(directions=8, repetitions=3, seed=0)


@pytest.fixture(scope="module")
def null_8():
    """1500 symmetric subjects through 8 epochs, isotropic noise: the robust (default) fit."""
    return cal.run("isotropic", 8, 1500)


@pytest.mark.xdist_group("null_8")  # the 1500 fits are computed once, on one worker, for both tests that read them
def test_robust_curl_test_size_at_8_epochs(null_8):
    """Size 0.05 +/- 0.017 (3 binomial SD at 1500 fits). The Bell-McCaffrey df here is about 4-14; with
    df = 2n - 4 = 12 the size is about 0.077 and with a normal reference 0.10, outside the band."""
    assert 0.033 <= null_8.size <= 0.067, null_8.size


@pytest.mark.xdist_group("null_8")
def test_robust_intervals_cover_95_percent_at_8_epochs(null_8):
    cover = null_8.cover.mean(axis=0)
    assert np.all((0.935 <= cover) & (cover <= 0.965)), cover
    assert 0.933 <= null_8.curl_cover.mean() <= 0.967
    assert null_8.sd_over_se == pytest.approx(1.0, abs=0.08)


@pytest.mark.parametrize("condition, n_epochs", [("anisotropic 10:1", 16), ("correlation 0.9", 8)])
def test_robust_curl_test_size_under_anisotropic_and_correlated_noise(condition, n_epochs):
    out = cal.run(condition, n_epochs, 600, seed0=50_000)
    assert 0.025 <= out.size <= 0.075, out.size  # 3 binomial SD at 600 fits
    assert np.all(np.abs(out.cover.mean(axis=0) - 0.95) <= 0.027), out.cover.mean(axis=0)


def test_classical_covariance_is_calibrated_when_epochs_are_homoskedastic():
    out = cal.run("anisotropic 10:1", 8, 800, seed0=90_000, cov="classical")
    assert 0.027 <= out.size <= 0.073, out.size
    assert np.all(np.abs(out.cover.mean(axis=0) - 0.95) <= 0.023), out.cover.mean(axis=0)


@pytest.mark.parametrize("condition, n_epochs, seed0, tol", [("cv 0.03", 8, 71_000, 0.2), ("cv 0.1", 16, 70_000, 0.1)])
def test_robust_se_under_trial_to_trial_variability_is_the_true_sd(condition, n_epochs, seed0, tol):
    """Stiffness CV 0.03-0.1: the RMS of the reported curl SE is the true SD (at 16 epochs within 10 %, 3 SD of
    the ratio at 400 fits; at 8 it is 5-15 % above: the working model's 4 parameters come from 12 error
    contrasts), and the SD is the design's prediction. Fails with the classical covariance (SE 3.1-3.8 times
    the SD) and with the CR2 adjustment of a common covariance (1.4 times at 16 epochs, 1.6 at 8: the gain
    variance leaking through the hat matrix)."""
    from ident.design import NoiseModel, predict_static

    cv = cal.CONDITIONS[condition][3]
    out = cal.run(condition, n_epochs, 400, seed0=seed0)
    des = predict_static(cal.schedule(n_epochs), cal.KS, NoiseModel(0.1, None, 20e-6, cv))
    assert out.curl.std(ddof=1) / des.curl_se == pytest.approx(1.0, abs=0.1)
    assert np.sqrt(np.mean(out.curl_se**2)) / des.curl_se == pytest.approx(1.0, abs=tol)
    assert des.reported_se / des.curl_se == pytest.approx(1.0, abs=1e-6)
    # the test keeps its level, two-sided at 3 binomial SD (the >= 2000-fit rows are docs/validation.md's table)
    assert abs(out.size - 0.05) <= 3 * np.sqrt(0.05 * 0.95 / 400), out.size


def test_robust_tests_and_intervals_take_the_exact_reference_under_the_fitted_working_model():
    """The robust unweighted fit's p-value and intervals are those of its CR2 t statistics' exact distribution
    under its own REML working model (`ident.exact`), not t at the Bell-McCaffrey df: at 8 epochs and
    stiffness CV 0.1 the two critical values differ by 5-15 %. The Huber, classical and symmetric fits keep t."""
    from scipy import stats

    from ident.exact import ExactReference
    from ident.inference import t_test
    from ident.robust import working_model

    rec = cal.recording("cv 0.1", 8, 3)
    fit = fit_static(rec)
    d, r = fit.means.displacement, fit.residuals
    contrasts = np.vstack([np.eye(4), [0.0, -1.0, 1.0, 0.0]])
    ref = ExactReference(d, contrasts, working_model(d, r, fit.K))
    p, (lo, hi) = fit.curl_test(0.05)
    assert p == pytest.approx(ref.sf(4, fit.curl / fit.curl_se), rel=1e-9)
    q = ref.critical(4, 0.05)
    assert (lo, hi) == pytest.approx((fit.curl - q * fit.curl_se, fit.curl + q * fit.curl_se), rel=1e-6)
    ci = fit.conf_int(0.10)
    crit = np.array([ref.critical(j, 0.10) for j in range(4)]).reshape(2, 2)
    np.testing.assert_allclose(ci[..., 1] - fit.params, crit * fit.K_se, rtol=1e-6)
    assert abs(q / stats.t.isf(0.025, fit.curl_df) - 1) > 0.03, (q, fit.curl_df)
    assert abs(p - t_test(fit.curl, fit.curl_se, fit.curl_df)[0]) > 1e-3
    out = fit.to_dict()
    assert out["curl_reference"] == "exact" and out["curl_p"] == pytest.approx(p)
    for options in ({"variant": "huber"}, {"cov": "classical"}, {"variant": "symmetric"}):
        assert fit_static(rec, **options).to_dict()["curl_reference"] == "t", options


def test_classical_f_test_rejects_at_about_alpha():
    """The nested F-test (classical, homoskedastic epochs) on 800 isotropic nulls."""
    sched = cal.schedule(8)
    # the F-test reads the fit's Sigma-hat and K alone, the same to the bit whichever covariance is asked (checked)
    rej = [fit_static(cal.recording("isotropic", 8, s, sched=sched), cov="classical").curl_f_test()[1] < 0.05
           for s in range(800)]
    assert 0.027 <= np.mean(rej) <= 0.073


@pytest.mark.parametrize("n_epochs", [8, 12, 24])
def test_huber_curl_test_size(n_epochs):
    """Huber (weights treated as fixed, weighted CR2): size 0.05 +/- 0.03 over 300 isotropic nulls; a
    covariance 10x too large gives 0, one 10x too small more than 0.4."""
    sched = ramp_and_hold(directions=n_epochs, repetitions=1, seed=0)
    rej = [fit_static(cal.recording("isotropic", 8, s, sched=sched), variant="huber").curl_test()[0] < 0.05
           for s in range(300)]
    assert 0.02 <= np.mean(rej) <= 0.08, np.mean(rej)


@pytest.mark.parametrize("n_epochs", [8, 24])
def test_tls_curl_test_size(n_epochs):
    """TLS (epoch bootstrap, degenerate resamples left out): size 0.05 +/- 0.03 over 200 isotropic nulls."""
    sched = ramp_and_hold(directions=n_epochs, repetitions=1, seed=0)
    fits = [fit_static(cal.recording("isotropic", 8, s, sched=sched), variant="tls") for s in range(200)]
    rate = np.mean([f.curl_test()[0] < 0.05 for f in fits])
    assert 0.015 <= rate <= 0.085, rate
    assert fits[0].to_dict()["cov_type"] == "bootstrap"


def test_tls_bootstrap_leaves_out_degenerate_resamples():
    """4 epochs in 2 directions: many resamples hold one direction only; they are counted, not fitted."""
    rng = np.random.default_rng(5)
    d = np.array([[0.008, 0.0], [-0.008, 0.0], [0.0, 0.008], [0.0, -0.008]])
    f = -d @ KS.T + 0.05 * rng.standard_normal((4, 2))
    with pytest.warns(DataWarning, match="could not identify K"):
        k, cov, dropped = fit_tls(d, f, np.full(2, 1e-5), np.full(2, 0.05), n_boot=400, seed=1)
    assert 0.1 * 400 < dropped < 0.9 * 400
    ls_se = np.sqrt(np.diag(np.kron((f + d @ k.T).T @ (f + d @ k.T) / 2, np.linalg.inv(d.T @ d))))
    assert np.all(np.sqrt(np.diag(cov)) < 20 * np.maximum(ls_se, 0.05))  # no resample with a singular design


def test_cr2_blocks_are_statsmodels_hc2():
    """Each force row's block of the CR2 covariance is that row's OLS HC2 covariance (statsmodels)."""
    sm = pytest.importorskip("statsmodels.api")
    rng = np.random.default_rng(2)
    d = rng.standard_normal((12, 2)) * 0.008
    f = -d @ KS.T + rng.standard_normal((12, 2)) * [0.1, 0.3] * (1 + rng.random((12, 1)))
    resid = f + d @ np.linalg.lstsq(d, -f, rcond=None)[0]
    cov = cr2_cov(d, resid)
    for row in range(2):
        ref = sm.OLS(-f[:, row], d).fit(cov_type="HC2").cov_params()
        np.testing.assert_allclose(cov[2 * row : 2 * row + 2, 2 * row : 2 * row + 2], ref, rtol=1e-10)


def _gain_epochs(n, seed, v=0.01, sigma=np.diag([1e-4, 4e-4])):
    """Epoch means of a subject whose stiffness gain varies with variance v, 8 mm in 8 directions."""
    rng = np.random.default_rng(seed)
    ang = np.arange(n) * 2 * np.pi / 8
    d = 0.008 * np.column_stack([np.cos(ang), np.sin(ang)])
    gain = 1 + np.sqrt(v) * rng.standard_normal(n)
    f = -gain[:, None] * (d @ KS.T) + rng.multivariate_normal([0, 0], sigma, n)
    k = np.linalg.lstsq(d, -f, rcond=None)[0].T
    return d, f + d @ k.T, k


@pytest.mark.parametrize("n", [40, 160])
def test_working_model_recovers_the_gain_variance(n):
    """v = 0.01 (CV 0.1): the mean of v-hat over 50 draws within 3 SE (SD 0.0024 at 40 epochs by REML, 0.0015
    at 160 by moments); at 40 the REML Sigma-hat too, within 20 %."""
    from ident.robust import REML_MAX_EPOCHS, working_model

    assert (n <= REML_MAX_EPOCHS) == (n == 40)
    vs, sig = [], []
    for seed in range(50):
        d, resid, k = _gain_epochs(n, seed)
        om = working_model(d, resid, k)
        g = d @ k.T
        dg = np.outer(g[0], g[0]) - np.outer(g[2], g[2])  # Omega_0 - Omega_2 = v (g_0 g_0^T - g_2 g_2^T)
        vs.append(np.sum((om[0] - om[2]) * dg) / np.sum(dg * dg))
        sig.append(np.diag(om[0] - vs[-1] * np.outer(g[0], g[0])))
    sd = 0.0024 if n == 40 else 0.0015
    assert abs(np.mean(vs) - 0.01) < 3 * sd / np.sqrt(50), np.mean(vs)
    if n == 40:
        np.testing.assert_allclose(np.mean(sig, axis=0), [1e-4, 4e-4], rtol=0.2)


def test_cr2_is_unbiased_under_its_working_model():
    """E[CR2] = (I (x) C) [sum Omega_i (x) d_i d_i^T] (I (x) C) exactly when the adjustment uses the true Omega_i
    (the expectation of a quadratic form, no simulation), while the common-covariance adjustment exceeds it."""
    from ident.robust import _adjustments

    d, _, _ = _gain_epochs(8, 0)
    g = d @ KS.T
    omega = 1e-4 * np.eye(2) + 0.01 * np.einsum("jr,js->jrs", g, g)
    c = np.linalg.inv(d.T @ d)
    bread = np.kron(np.eye(2), c)
    truth = bread @ sum(np.kron(o, np.outer(x, x)) for o, x in zip(omega, d)) @ bread
    for om, expect_equal in ((omega, True), (None, False)):
        resid_maker, adj = _adjustments(d, c, om)
        leaked = np.einsum("ij,jrs->irs", resid_maker**2, omega)  # E[e_i e_i^T]
        meat_i = np.einsum("irs,ist,iut->iru", adj, leaked, adj)  # E[(A_i e_i)(A_i e_i)^T]
        expected = bread @ sum(np.kron(m, np.outer(x, x)) for m, x in zip(meat_i, d)) @ bread
        curl = np.array([0.0, -1.0, 1.0, 0.0])
        ratio = (curl @ expected @ curl) / (curl @ truth @ curl)
        if expect_equal:
            np.testing.assert_allclose(expected, truth, rtol=1e-9, atol=1e-12 * np.abs(truth).max())
        else:
            assert ratio > 1.3, ratio


def test_json_names_the_covariance_and_the_df():
    fit = fit_static(cal.recording("isotropic", 16, 1))
    out = fit.to_dict()
    assert out["cov_type"] == "robust" and out["curl_df"] == fit.curl_df and 6 < fit.curl_df < 28
    assert fit_static(cal.recording("isotropic", 16, 1), cov="classical").to_dict()["cov_type"] == "classical"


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


def _restricted_loglik(d, resid, k, sigma, v):
    """The restricted log-likelihood of the residuals under Omega_i = Sigma + v (K d_i)(K d_i)^T, written
    independently of `ident.robust`: the error contrasts N^T e (N an orthonormal basis of D's left null space)
    with their dense covariance."""
    n, dof = d.shape
    basis = np.linalg.svd(d, full_matrices=True)[0][:, dof:]  # (n, n - dof)
    g = d @ k.T
    cov_e = np.zeros((n * dof, n * dof))  # vec e, epoch-major
    for i in range(n):
        cov_e[i * dof:(i + 1) * dof, i * dof:(i + 1) * dof] = sigma + v * np.outer(g[i], g[i])
    t = np.kron(basis.T, np.eye(dof))
    zc, cov_z = t @ resid.ravel(), t @ cov_e @ t.T
    sign, logdet = np.linalg.slogdet(cov_z)
    return -0.5 * logdet - 0.5 * zc @ np.linalg.solve(cov_z, zc) if sign > 0 else -np.inf


def test_the_working_model_is_a_maximum_of_the_restricted_likelihood(monkeypatch):
    """The working model (Sigma, v) is a maximum of the restricted likelihood: on 30 fits at 8 epochs, stiffness
    CV 0.1, a Nelder-Mead search (scipy) started from it in (Sigma's Cholesky factor, sqrt v) climbs more than
    1e-4 on at most 1 (measured: 1, by 0.42, a ridge where V is nearly singular). Fisher scoring alone, projected
    onto Sigma's boundary where these maxima lie (Sigma singular), stops short: the search climbs from it on
    at least 10 (measured: 16), and the working model is never below it."""
    import functools

    from scipy import optimize

    import ident.robust as robust

    sched = cal.schedule(8)
    fits = [fit_static(cal.recording("cv 0.1", 8, seed, sched=sched)) for seed in range(30)]

    def climbs():
        lls, gains = [], []
        for fit in fits:
            d, resid, k = fit.means.displacement, fit.residuals, fit.K
            om = robust.working_model(d, resid, k)
            g = d @ k.T
            # Omega_i = Sigma + v g_i g_i^T: v and Sigma back from two epochs' difference and one epoch
            dg = np.outer(g[0], g[0]) - np.outer(g[2], g[2])
            v = float(np.sum((om[0] - om[2]) * dg) / np.sum(dg * dg))
            sigma = om[0] - v * np.outer(g[0], g[0])
            ours = _restricted_loglik(d, resid, k, sigma, v)

            def minus(p):
                lo = np.array([[p[0], 0.0], [p[1], p[2]]])
                return -_restricted_loglik(d, resid, k, lo @ lo.T, p[3] ** 2)

            lo = np.linalg.cholesky(sigma + 1e-12 * np.trace(sigma) * np.eye(2))
            res = optimize.minimize(minus, [lo[0, 0], lo[1, 0], lo[1, 1], np.sqrt(v)], method="Nelder-Mead",
                                    options={"xatol": 1e-9, "fatol": 1e-9, "maxfev": 2000})
            lls.append(ours)
            gains.append(-res.fun - ours)
        return np.array(lls), np.array(gains)

    ll, gain = climbs()
    monkeypatch.setattr(robust, "_reml", functools.partial(robust._reml, polish=False))
    ll_scoring, gain_scoring = climbs()
    assert np.sum(gain > 1e-4) <= 1, np.round(gain, 5)
    assert np.sum(gain_scoring > 1e-4) >= 10, np.round(gain_scoring, 5)
    assert np.all(ll >= ll_scoring - 1e-9), np.min(ll - ll_scoring)

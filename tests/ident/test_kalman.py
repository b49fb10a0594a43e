"""Kalman K(t): the likelihood and the bands' variance against independent computations, and the
bands' calibration over seeded repeats (kalman_cases.py; the benchmark runs the same cases at scale)."""

import numpy as np
import pytest

from ident import fit_kalman, kalman_loglik
from ident.timedomain.kalman import _noise_cov, _smooth

from .kalman_cases import recording, run



def _model(seed=0, m=40, n=4):
    rng = np.random.default_rng(seed)
    H = rng.standard_normal((m, 2, n))
    R = np.array([[0.8, 0.3], [0.3, 0.5]])
    q = np.array([0.05, 0.0, 0.2, 0.01])
    z = np.einsum("mij,mj->mi", H, np.cumsum(rng.standard_normal((m, n)) * np.sqrt(q), axis=0))
    return z + rng.multivariate_normal([0, 0], R, m), H, q, R, rng.standard_normal(n), np.eye(n) * 3.0


def test_batched_likelihood_equals_filterpy():
    from filterpy.kalman import KalmanFilter

    z, H, q, R, x0, p0 = _model()
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x, kf.P, kf.F, kf.Q, kf.R = x0.copy(), p0.copy(), np.eye(4), np.diag(q), R
    total = 0.0
    for k in range(z.shape[0]):
        kf.predict()
        kf.update(z[k], H=H[k])
        total += kf.log_likelihood
    # a batch of three models, the filterpy one in the middle
    qs = np.stack([q * 2, q, q / 2])
    Rs = np.stack([R * 0.5, R, R * 2])
    out = kalman_loglik(z, H, qs, Rs, x0, p0)
    assert out[1] == pytest.approx(total, rel=1e-10, abs=1e-9)
    assert out[0] != pytest.approx(total, rel=1e-3) and out[2] != pytest.approx(total, rel=1e-3)


def test_band_variance_is_the_smoother_variance_given_the_path():
    """_noise_cov against P I P from the stacked (m n x m n) precision of the random walk."""
    z, H, q, R, x0, p0 = _model(m=25)
    q = np.maximum(q, 1e-12)
    xs, ps, gains = _smooth(z, H, q, R, x0, p0)
    m, n = xs.shape
    omega = np.zeros((m * n, m * n))
    omega[:n, :n] = np.linalg.inv(p0 + np.diag(q))  # filterpy predicts before the first update
    for k in range(1, m):
        d = np.zeros((n, m * n))
        d[:, (k - 1) * n : k * n], d[:, k * n : (k + 1) * n] = -np.eye(n), np.eye(n)
        omega += d.T @ np.diag(1 / q) @ d
    info = np.einsum("mji,jk,mkl->mil", H, np.linalg.inv(R), H)
    big_info = np.zeros_like(omega)
    for k in range(m):
        big_info[k * n : (k + 1) * n, k * n : (k + 1) * n] = info[k]
    P = np.linalg.inv(omega + big_info)
    V = P @ big_info @ P
    blocks = lambda A: np.array([A[k * n : (k + 1) * n, k * n : (k + 1) * n] for k in range(m)])  # noqa: E731
    assert np.allclose(blocks(P), ps, atol=1e-6)
    assert np.allclose(blocks(V), _noise_cov(ps, gains, info), atol=1e-6)


@pytest.fixture(scope="module")
def outcomes(request):
    """The seeded outcomes of one case (12 Kalman fits), computed once per case: each case's test is its own
    xdist group, so the three cases run on both workers."""
    case = request.param
    return {case: [run(case, seed) for seed in range(12)]}


@pytest.mark.parametrize("outcomes", ["ramp"], indirect=True, ids=["ramp"])
@pytest.mark.xdist_group("kalman_ramp")
def test_ramp_bands_cover_95_percent(outcomes):
    """K rising 200 -> 600 N/m over 10 s: the drifting entries' bands cover 0.95 (12 records, instants
    1 s from the ends). The Bayesian posterior variance covers 1.00; bands x0.5 about 0.67."""
    inside = np.concatenate([o.inside for o in outcomes["ramp"]])
    diag = inside[:, [0, 1], [0, 1]].mean()
    assert 0.92 <= diag <= 0.98, diag
    z = np.concatenate([o.z for o in outcomes["ramp"]])[:, [0, 1], [0, 1]]
    assert 0.85 <= np.sqrt(np.mean(z**2)) <= 1.15, np.sqrt(np.mean(z**2))
    # the estimate follows the ramp: the fitted Kxx spans most of the 0.8 rise (1 s trimmed from each end)
    assert all(0.7 <= o.kxx_range <= 0.9 for o in outcomes["ramp"])
    assert all(o.fit.process_noise_groups["K_diagonal"] > 0.01 for o in outcomes["ramp"])


@pytest.mark.parametrize("outcomes", ["coloured"], indirect=True, ids=["coloured"])
@pytest.mark.xdist_group("kalman_coloured")
def test_constant_stiffness_under_coloured_noise_stays_constant_and_covered(outcomes):
    """Constant K, 5 Hz coloured force noise: Kxx(t) does not wander (range under 5 % of Kxx in at
    least 11 of 12 records; white-noise filtering wandered over 22 %), and the standardised errors
    have RMS 1 (0.7-1.3 over 48 entry-records; bands x0.5 give 2, x10 give 0.1)."""
    outs = outcomes["coloured"]
    assert sum(o.kxx_range < 0.05 for o in outs) >= 11, [o.kxx_range for o in outs]
    z = np.concatenate([o.z for o in outs])
    rms = np.sqrt(np.mean(z**2))
    assert 0.7 <= rms <= 1.3, rms
    assert np.concatenate([o.inside for o in outs]).mean() >= 0.9
    assert all(o.fit.whitening_order >= 1 for o in outs)


@pytest.mark.parametrize("outcomes", ["anisotropic"], indirect=True, ids=["anisotropic"])
@pytest.mark.xdist_group("kalman_anisotropic")
def test_anisotropic_noise_is_calibrated_on_each_row(outcomes):
    """0.4 N on x and 0.05 N on y: the 2x2 R keeps each row's errors at RMS 1 (one pooled scalar R
    made row y's about 0.2 and row x's 1.4)."""
    outs = outcomes["anisotropic"]
    z = np.concatenate([o.z for o in outs])
    for row in range(2):
        rms = np.sqrt(np.mean(z[:, row] ** 2))
        assert 0.7 <= rms <= 1.3, (row, rms)
    r = np.array([o.fit.measurement_cov for o in outs])
    assert np.all(r[:, 0, 0] > 2 * r[:, 1, 1])  # R also holds the (isotropic) encoder-noise term


@pytest.mark.parametrize(("seed", "duration", "most"), [(0, 10.0, 12), (1, 10.0, 12), (101, 20.0, 22)])
def test_the_maximisation_takes_the_floor_and_climbs_from_it_in_few_iterations(monkeypatch, seed, duration, most):
    """Constant K: the likelihood is flat towards q = 0 for every group, and Newton's steps (log q about -1 each,
    gains falling by e) took 23 and 19 filter passes on the two 10 s records to get there; with the floor among
    the candidates 11 and 7. On the 20 s record a K group's drift is supported once it is off the floor (then
    pruned by the test): from the floor the undamped step overshoots and the damped ones crept (45 passes; 25 before
    the floor candidates); with fractions of the undamped step among the candidates 19. The fits' K(t) and SEs are
    the same as before both changes to 2e-5 SE (measured on 18 records at 10 s and 20 s, 3 cases)."""
    import ident.timedomain.kalman as km

    passes = []
    counted = km.kalman_loglik
    monkeypatch.setattr(km, "kalman_loglik", lambda *args: passes.append(1) or counted(*args))
    fit = fit_kalman(recording("anisotropic", seed, duration)[0])
    assert len(passes) <= most, len(passes)
    assert all(q == pytest.approx(km.Q_FLOOR, rel=1e-3) for q in fit.process_noise_groups.values())


def test_fixed_process_noise_and_output():
    rec, _ = recording("ramp", 0, 10.0)
    fit = fit_kalman(rec, process_noise=0.03)
    out = fit.to_dict()
    assert out["method"] == "timevarying" and out["tv_method"] == "kalman" and out["process_noise"] == 0.03
    assert set(out["process_noise_groups"]) == {"K_diagonal", "K_offdiagonal", "B", "F0"}
    assert np.array(out["measurement_cov"]).shape == (2, 2) and out["whitening_order"] >= 0
    assert len(out["t"]) == len(out["K_t"]) == len(out["K_t_lo"])
    assert {"Kxx", "Kxx_lo", "Kyy_hi"} <= set(fit.to_frame().columns)
    assert "95% band" in fit.summary()

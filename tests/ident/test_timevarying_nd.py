"""The time-varying estimators (Kalman and ensemble) in one coordinate (a joint) and in space.

Recovery of a K(t) ramp on nearly noise-free data (3 % of the truth's K_t, away from the edges), the
bands' calibration over small seeded repeat studies (coverage within limits that bands 1.5 times too
wide or too narrow miss), the curl over time in space (against [K32 - K23, K13 - K31, K21 - K12]
computed here), and the JSON, frame and summary outputs by dimension.

The schedule and the subject's noise take different seeds: with one seed for both, the noise stream
repeats the perturbation's draws and correlates with the regressors (a joint's ensemble then covered
0.92 for a nominal 0.95, with errors of -0.9 SE at fixed instants over 80 ensembles).
"""

import json

import numpy as np
import pytest
from scipy import stats

from ident import fit_ensemble, fit_kalman, kalman_loglik
from ident.timedomain.kalman import PROCESS_NOISE_GROUPS, _correlation, _partial_correlations, process_noise_groups
from protocols import DesignError, stochastic
from synthetic import LinearSubject, Noise

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("timevarying_nd")

K1, K1_FINAL, B1, M1 = [[150.0]], [[250.0]], [[1.5]], [[0.02]]  # N m/rad, N m s/rad, kg m^2
K3 = np.array([[300.0, 20.0, 10.0], [30.0, 250.0, 5.0], [0.0, 15.0, 200.0]])  # curl (10, 10, 10) N/m
K3_FINAL = 1.6 * K3
RMS = {1: 0.05, 3: 0.003}  # rad, m


def _subject(d: int, noise: Noise, ramp: bool = True) -> LinearSubject:
    if d == 1:
        return LinearSubject(K=K1, K_final=K1_FINAL if ramp else None, B=B1, M=M1, coordinates="joint", noise=noise)
    return LinearSubject(K=K3, K_final=K3_FINAL if ramp else None, B=np.eye(3) * 5.0, M=np.eye(3) * 1.2, noise=noise)


def _record(d: int, seed: int, duration: float, noise: Noise):
    sched = stochastic(rms=RMS[d], bandwidth=8.0, duration=duration, dof=d, taper=0.5, baseline=0.001, rest=0.001,
                       seed=seed)
    return _subject(d, noise).simulate(sched, seed=50_000 + seed)


def _trials(d: int, n: int, seed0: int, noise: Noise, duration: float = 0.6):
    out = []
    for r in range(n):
        sched = stochastic(rms=RMS[d], bandwidth=8.0, duration=duration, dof=d, taper=0.1, baseline=0.25, rest=0.25,
                           seed=seed0 + r)
        out.append(_subject(d, noise).simulate(sched, seed=7_000_000 + seed0 + r))
    return out


def _truth_at(rec, t):
    """The truth's K_t (rows t, then K row by row) at times t: (m, d, d)."""
    kt = np.array(rec.metadata["truth"]["K_t"])
    d = int(round(np.sqrt(kt.shape[1] - 1)))
    return np.stack([np.interp(t, kt[:, 0], kt[:, 1 + k]) for k in range(d * d)], axis=1).reshape(-1, d, d)


def _curl3(K):
    """The axial vector [K32 - K23, K13 - K31, K21 - K12] of each K (..., 3, 3), in the 1-based notation."""
    return np.stack([K[..., 2, 1] - K[..., 1, 2], K[..., 0, 2] - K[..., 2, 0], K[..., 1, 0] - K[..., 0, 1]], axis=-1)


def _rel_err(est, truth):
    """Per-instant ||K - K_true||_F / ||K_true||_F."""
    return np.linalg.norm(est - truth, axis=(1, 2)) / np.linalg.norm(truth, axis=(1, 2))


def _z_from_bands(est, lo, hi, truth, q):
    """(estimate - truth) in units of the band's own half-width / q, so a band of the wrong width shows."""
    return (est - truth) / ((hi - lo) / (2.0 * q))


# --- the filter's pieces in any dimension ---------------------------------------------------------


@pytest.mark.parametrize("d", [1, 3])
def test_batched_likelihood_equals_filterpy_in_one_and_three_coordinates(d):
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(d)
    m, n = 30, 5
    H = rng.standard_normal((m, d, n))
    R = np.eye(d) * 0.6 + (0.2 if d > 1 else 0.0)
    q = np.array([0.05, 0.0, 0.2, 0.01, 0.03])
    z = np.einsum("mij,mj->mi", H, np.cumsum(rng.standard_normal((m, n)) * np.sqrt(q), axis=0))
    z = z + rng.multivariate_normal(np.zeros(d), R, m)
    x0, p0 = rng.standard_normal(n), np.eye(n) * 2.0
    kf = KalmanFilter(dim_x=n, dim_z=d)
    kf.x, kf.P, kf.F, kf.Q, kf.R = x0.copy(), p0.copy(), np.eye(n), np.diag(q), R
    total = 0.0
    for k in range(m):
        kf.predict()
        kf.update(z[k], H=H[k])
        total += kf.log_likelihood
    out = kalman_loglik(z, H, np.stack([q, 2 * q]), np.stack([R, R]), x0, p0)
    assert out[0] == pytest.approx(total, rel=1e-10, abs=1e-9)
    assert out[1] != pytest.approx(total, rel=1e-3)


def test_measurement_correlations_by_partial_correlations():
    """R's correlations come from canonical partial correlations: any values give a positive definite
    matrix, the map inverts, and in the plane the one parameter is the correlation itself."""
    rng = np.random.default_rng(4)
    c = np.corrcoef(rng.standard_normal((3, 8)))
    assert np.allclose(_correlation(_partial_correlations(c)[None])[0], c, atol=1e-12)
    many = _correlation(np.tanh(3.0 * rng.standard_normal((200, 3))))
    assert np.all(np.linalg.eigvalsh(many)[:, 0] > 0) and np.allclose(many[:, [0, 1, 2], [0, 1, 2]], 1.0)
    assert _correlation(np.array([[0.3]]))[0, 0, 1] == 0.3
    assert _correlation(np.zeros((1, 0))).shape == (1, 1, 1)


def test_process_noise_groups_by_dimension():
    assert process_noise_groups(2) == {"K_diagonal": [2, 5], "K_offdiagonal": [3, 4], "B": [6, 7, 8, 9],
                                       "F0": [0, 1]}
    assert list(process_noise_groups(1)) == ["K_diagonal", "B", "F0"]  # a 1x1 K has no off-diagonal
    g3 = process_noise_groups(3)
    assert list(g3) == list(PROCESS_NOISE_GROUPS)
    assert [len(v) for v in g3.values()] == [3, 6, 9, 3] and g3["K_diagonal"] == [3, 7, 11]


# --- recovery on nearly noise-free data ----------------------------------------------------------


@pytest.fixture(scope="module")
def joint_kalman():
    rec = _record(1, 1, 10.0, Noise(0.01, 0.0))
    return rec, fit_kalman(rec)


@pytest.fixture(scope="module")
def space_kalman():
    rec = _record(3, 1, 7.0, Noise(0.02, 0.0))
    return rec, fit_kalman(rec)


def test_kalman_recovers_a_joint_stiffness_ramp(joint_kalman):
    """150 -> 250 N m/rad: K(t) within 3 % of the truth 1 s from either end (0.14 % measured); K drifts
    by maximum likelihood, B stays put."""
    rec, fit = joint_kalman
    assert fit.K_t.shape == (fit.t.size, 1, 1) and fit.curl_t is None and fit.curl_bands() == (None, None)
    sel = (fit.t >= fit.t[0] + 1.0) & (fit.t <= fit.t[-1] - 1.0)
    err = _rel_err(fit.K_t[sel], _truth_at(rec, fit.t[sel]))
    assert err.max() < 0.03, err.max()
    assert set(fit.process_noise_groups) == {"K_diagonal", "B", "F0"}
    assert fit.process_noise_groups["K_diagonal"] > 0.001
    assert np.asarray(fit.measurement_cov).shape == (1, 1)
    assert fit.B_t[sel, 0, 0] == pytest.approx(1.5, rel=0.05)


def test_kalman_recovers_a_stiffness_ramp_in_space(space_kalman):
    """A 3x3 K with curl (10, 10, 10) N/m growing by 60 %, q by maximum likelihood: K(t) within 3 % (0.5 %
    measured) and the curl vector within 3 % of ||K|| (0.16 %) of its truth at every instant away from the
    edges."""
    rec, fit = space_kalman
    assert fit.K_t.shape == (fit.t.size, 3, 3) and fit.curl_t.shape == (fit.t.size, 3)
    sel = (fit.t >= fit.t[0] + 1.0) & (fit.t <= fit.t[-1] - 1.0)
    truth = _truth_at(rec, fit.t[sel])
    err = _rel_err(fit.K_t[sel], truth)
    assert err.max() < 0.03, err.max()
    curl_err = np.abs(fit.curl_t[sel] - _curl3(truth)) / np.linalg.norm(truth, axis=(1, 2))[:, None]
    assert curl_err.max() < 0.03, curl_err.max()
    assert np.allclose(fit.curl_t, _curl3(fit.K_t))
    assert fit.process_noise_groups["K_diagonal"] > 0.005
    assert np.asarray(fit.measurement_cov).shape == (3, 3)
    lo, hi = fit.curl_bands()
    assert lo.shape == hi.shape == (fit.t.size, 3) and np.all(lo < fit.curl_t) and np.all(fit.curl_t < hi)


@pytest.mark.parametrize("d", [1, 3])
def test_ensemble_recovers_a_stiffness_ramp(d):
    """Noise-free trials: the ensemble's K(t) within 3 % of the truth over 0.1-0.5 s after the onset (the
    onset itself has no displacement to regress on), and the curl in space."""
    trials = _trials(d, 3 * d + 6, 11, Noise(0.0, 0.0))
    fit = fit_ensemble(trials, before=0.0, after=0.6)
    assert fit.K_t.shape == (fit.t.size, d, d) and fit.df == len(trials) - 1 - 3 * d
    sel = (fit.t >= 0.1) & (fit.t <= 0.5)
    truth = _truth_at(trials[0], fit.t[sel] + trials[0].epochs[0].onset)
    err = _rel_err(fit.K_t[sel], truth)
    assert err.max() < 0.03, err.max()
    if d == 3:
        curl_err = np.abs(fit.curl_t[sel] - _curl3(truth)) / np.linalg.norm(truth, axis=(1, 2))[:, None]
        assert curl_err.max() < 0.03, curl_err.max()


def test_ensemble_needs_more_trials_than_regressors_per_row():
    with pytest.raises(DesignError, match=r"at least 5 repeated trials \(3 regressors"):
        fit_ensemble(_trials(1, 4, 0, Noise(0.1, 0.0)))
    with pytest.raises(DesignError, match=r"at least 11 repeated trials \(9 regressors"):
        fit_ensemble(_trials(3, 10, 0, Noise(0.1, 0.0)))


# --- the bands' calibration over seeded repeats --------------------------------------------------


def _kalman_study(d, seeds, duration, noise, **options):
    """Over the instants 1 s from either end: z from the bands' width, per entry (and curl component)."""
    zs, curl_zs = [], []
    q = stats.norm.ppf(0.975)
    for seed in seeds:
        rec = _record(d, seed, duration, noise)
        fit = fit_kalman(rec, **options)
        sel = (fit.t >= fit.t[0] + 1.0) & (fit.t <= fit.t[-1] - 1.0)
        truth = _truth_at(rec, fit.t)
        lo, hi = fit.bands(0.05)
        zs.append(_z_from_bands(fit.K_t, lo, hi, truth, q)[sel].reshape(-1))
        if d == 3:
            c_lo, c_hi = fit.curl_bands(0.05)
            curl_zs.append(_z_from_bands(fit.curl_t, c_lo, c_hi, _curl3(truth), q)[sel].reshape(-1))
    return np.concatenate(zs), (np.concatenate(curl_zs) if curl_zs else None), q


def _check_calibrated(z, q, what):
    """Coverage of the nominal 95 % bands in [0.88, 0.985] and the RMS of the standardised errors in
    [0.8, 1.25]: bands 1.5 times too wide cover about 0.995 (RMS 0.67), 1.5 times too narrow about
    0.80 (RMS 1.5)."""
    cover = float(np.mean(np.abs(z) <= q))
    rms = float(np.sqrt(np.mean(z**2)))
    assert 0.88 <= cover <= 0.985, (what, cover)
    assert 0.8 <= rms <= 1.25, (what, rms)
    return cover, rms


def test_kalman_joint_bands_cover_95_percent():
    """A joint's 150 -> 250 N m/rad ramp, 0.2 N m force and 10 urad encoder noise, q by maximum
    likelihood: 8 records of 8 s cover 0.930 (RMS z 1.07; bands x1.5 cover 0.993, /1.5 0.79; 10 records
    0.934, 1.06)."""
    z, _, q = _kalman_study(1, range(8), 8.0, Noise(0.2, 1e-5))
    _check_calibrated(z, q, "K")


def test_kalman_bands_in_space_cover_95_percent():
    """The 3x3 ramp, 0.2 N force and 10 um encoder noise, one q = 0.05 /sqrt(s) for every group, near the
    maximum-likelihood q of K's diagonal (that fit costs some 13 s a record in 3-D): 4 records of 7 s
    cover 0.93 (RMS z 1.01) on the nine entries; 16 records 0.94 (1.00).

    The curl's errors wander slowly (a few independent values a record), so 4 records pin its bands
    only loosely: 0.985 here (RMS 0.85), 0.97 (0.91) over 16 records, and 0.97-1.00 (RMS 0.68-1.03 per
    component) with the maximum-likelihood q over 6; in the plane the existing ramp case's curl gives
    RMS 0.86 over 6 records. The ensemble's test below holds the curl's bands to the strict limits."""
    z, curl_z, q = _kalman_study(3, range(4), 7.0, Noise(0.2, 1e-5), process_noise=0.05)
    _check_calibrated(z, q, "K")
    rms = float(np.sqrt(np.mean(curl_z**2)))
    assert 0.6 <= rms <= 1.5 and np.mean(np.abs(curl_z) <= q) >= 0.85, rms


def _ensemble_study(d, reps, n_trials, noise):
    zs, curl_zs = [], []
    for rep in range(reps):
        trials = _trials(d, n_trials, 1000 * rep, noise)
        fit = fit_ensemble(trials, before=0.0, after=0.6)
        q = stats.t.ppf(0.975, fit.df)
        pick = np.linspace(0, fit.t.size - 1, 11).astype(int)[1:]  # not the onset, where nothing has moved yet
        truth = _truth_at(trials[0], fit.t[pick] + trials[0].epochs[0].onset)
        lo, hi = fit.bands(0.05)
        zs.append(_z_from_bands(fit.K_t[pick], lo[pick], hi[pick], truth, q).reshape(-1))
        if d == 3:
            c_lo, c_hi = fit.curl_bands(0.05)
            curl_zs.append(_z_from_bands(fit.curl_t[pick], c_lo[pick], c_hi[pick], _curl3(truth), q).reshape(-1))
    return np.concatenate(zs), (np.concatenate(curl_zs) if curl_zs else None), q


def test_ensemble_joint_bands_cover_95_percent():
    """40 ensembles of 20 trials of a joint's ramp (t(16) bands at 10 instants): coverage 0.963 (RMS z 1.02;
    bands x1.5 cover 1.000, /1.5 0.82)."""
    z, _, q = _ensemble_study(1, 40, 20, Noise(0.2, 1e-5))
    _check_calibrated(z, q, "K")


def test_ensemble_bands_in_space_cover_95_percent():
    """16 ensembles of 26 trials in space (t(16) bands): the nine entries cover 0.949 (RMS z 1.07) and the
    three curl components 0.965 (1.04; the curl's t(R - 10) is at worst slightly conservative)."""
    z, curl_z, q = _ensemble_study(3, 16, 26, Noise(0.1, 1e-5))
    _check_calibrated(z, q, "K")
    _check_calibrated(curl_z, q, "curl")


# --- outputs by dimension ------------------------------------------------------------------------


def test_joint_json_frame_and_summary(joint_kalman):
    _, fit = joint_kalman
    out = json.loads(json.dumps(fit.to_dict()))
    assert out["dof"] == 1 and out["coordinates"] == "joint" and out["method"] == "timevarying"
    assert not [key for key in out if "curl" in key or key in ("ka", "ellipse", "ellipsoid", "heteronymous_feedback")]
    assert np.array(out["K_t"]).shape == (fit.t.size, 1) and np.array(out["K_t_lo"]).shape == (fit.t.size, 1)
    assert np.array(out["measurement_cov"]).shape == (1, 1)
    assert set(out["process_noise_groups"]) == {"K_diagonal", "B", "F0"}
    frame = fit.to_frame()
    assert list(frame.columns) == ["t", "K", "K_lo", "K_hi"]
    text = fit.summary()
    assert "N m/rad" in text and "N/m" not in text.replace("N m/rad", "") and "curl" not in text
    assert "95% band" in text and " Kxx" not in text


def test_space_json_frame_and_summary(space_kalman):
    _, fit = space_kalman
    out = json.loads(json.dumps(fit.to_dict()))
    assert out["dof"] == 3 and out["coordinates"] == "endpoint"
    assert len(out["curl"]) == 3 and out["curl"] == pytest.approx(_curl3(fit.K).tolist())
    assert "ellipsoid" in out and np.array(out["K_t"]).shape == (fit.t.size, 9)
    assert np.array(out["K_t"])[:, 5] == pytest.approx(fit.K_t[:, 1, 2])  # row by row: Kyz is the sixth
    for key in ("curl_t", "curl_t_lo", "curl_t_hi"):
        assert np.array(out[key]).shape == (fit.t.size, 3), key
    assert np.all(np.array(out["curl_t_lo"]) < np.array(out["curl_t_hi"]))
    assert np.array(out["measurement_cov"]).shape == (3, 3)
    frame = fit.to_frame()
    assert {"Kxz", "Kzy_lo", "Kzz_hi", "curl_x", "curl_y_lo", "curl_z_hi"} <= set(frame.columns)
    assert frame["curl_y"].to_numpy() == pytest.approx(fit.K_t[:, 0, 2] - fit.K_t[:, 2, 0])
    text = fit.summary()
    assert "Kzz" in text and "curl_z" in text and "(N/m, 95% band)" in text


def test_plane_outputs_keep_their_shape():
    """2-D: the same K_t rows of four and frame columns as before, plus the curl over time (numbers)."""
    K = np.array([[300.0, 20.0], [10.0, 220.0]])
    subject = LinearSubject(K=K, B=np.eye(2) * 5, M=np.eye(2), noise=Noise(0.05, 0.0))
    recs = [subject.simulate(stochastic(rms=0.003, bandwidth=8.0, duration=0.6, taper=0.1, baseline=0.25, rest=0.25,
                                        seed=r), seed=99 + r) for r in range(10)]
    fit = fit_ensemble(recs, before=0.0, after=0.6)
    out = fit.to_dict()
    assert out["dof"] == 2 and np.array(out["K_t"]).shape == (fit.t.size, 4)
    assert isinstance(out["curl"], float) and np.array(out["curl_t"]).shape == (fit.t.size,)
    assert fit.curl_t == pytest.approx(fit.K_t[:, 1, 0] - fit.K_t[:, 0, 1])
    assert list(fit.to_frame().columns)[:13] == ["t"] + [f"K{e}{s}" for e in ("xx", "xy", "yx", "yy")
                                                         for s in ("", "_lo", "_hi")]
    assert "Kxx            Kxy            Kyx            Kyy   (N/m, 95% band)" in fit.summary()

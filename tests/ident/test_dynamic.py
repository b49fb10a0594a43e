import numpy as np
import pytest
from scipy import signal

from ident import fit_dynamic
from protocols import ConditioningWarning, DesignError, Recording, multisine, ramp_and_hold
from synthetic import LinearSubject, Noise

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
    assert _rel(fit_dynamic(delayed, delay=0.0).K, K) > 0.01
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
    with pytest.raises(DesignError, match="missing: y displacement, y velocity, y acceleration"):
        fit_dynamic(only_x)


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

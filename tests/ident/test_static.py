import numpy as np
import pytest

from ident import Stiffness, fit_static
from protocols import ConditioningWarning, DataWarning, DesignError, RecordingError, ramp_and_hold
from synthetic import LinearSubject, Noise

KS = np.array([[320.0, -45.0], [-45.0, 210.0]])
B = np.array([[6.0, 1.0], [1.0, 5.0]])
M = np.array([[1.5, -0.3], [-0.3, 1.1]])
REALISTIC = Noise(force_rms=0.1, position_rms=20e-6)
STANDARD = ramp_and_hold(seed=11)


def with_ratio(ks: np.ndarray, ratio: float) -> np.ndarray:
    """Ks plus an antisymmetric part with ||Ka||_F / ||Ks||_F = ratio (ka > 0)."""
    a = ratio * np.linalg.norm(ks) / np.sqrt(2.0)
    return ks + np.array([[0.0, a], [-a, 0.0]])


def simulate(K, seed, *, schedule=STANDARD, noise=REALISTIC):
    return LinearSubject(K=K, B=B, M=M, noise=noise).simulate(schedule, seed=seed)


def test_noise_free_hold_gives_k_exactly():
    K = with_ratio(KS, 0.2)
    fit = fit_static(simulate(K, 0, noise=Noise(0.0, 0.0)))
    np.testing.assert_allclose(fit.K, K, rtol=1e-9)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_recovers_symmetric_k_within_3_se_and_does_not_flag(seed):
    fit = fit_static(simulate(KS, seed))
    assert fit.n_epochs == 40
    assert np.all(np.abs(fit.K - KS) < 3 * fit.K_se)
    out = fit.to_dict()
    assert out["heteronymous_feedback"] is False
    assert out["curl_ci"][0] < 0.0 < out["curl_ci"][1]


@pytest.mark.parametrize("seed", [4, 5, 6])
def test_flags_curl_at_ratio_015_with_right_sign(seed):
    K = with_ratio(KS, 0.15)
    assert Stiffness(K).antisym_ratio == pytest.approx(0.15)
    fit = fit_static(simulate(K, seed))
    assert np.all(np.abs(fit.K - K) < 3 * fit.K_se)
    out = fit.to_dict()
    assert out["heteronymous_feedback"] is True
    assert np.sign(out["curl"]) == np.sign(Stiffness(K).curl) == -1.0
    assert abs(out["curl"] - Stiffness(K).curl) < 3 * out["curl_se"]
    assert out["curl_p"] <= 1e-6  # the exact reference reports tails below 1e-6 as 1e-6 (`ident.exact.P_FLOOR`)


def test_symmetric_variant_recovers_symmetric_k():
    fit = fit_static(simulate(KS, 8), variant="symmetric")
    assert fit.K[0, 1] == fit.K[1, 0]
    assert np.all(np.abs(fit.K - KS) < 3 * fit.K_se)
    assert fit.to_dict()["curl_p"] is None


def test_curl_test_false_positive_rate_is_about_alpha():
    """200 symmetric subjects: the 5 % curl test rejects 5 % of the time (binomial 99.9 % band: 1-19 of 200)."""
    sched = ramp_and_hold(directions=8, repetitions=2, seed=0)
    rejections = sum(fit_static(simulate(KS, seed, schedule=sched)).curl_test()[0] < 0.05 for seed in range(200))
    assert 1 <= rejections <= 19


def test_all_in_one_direction_is_a_design_error():
    sched = ramp_and_hold(directions=[30.0, 210.0], repetitions=3)
    with pytest.raises(DesignError, match="one line.*30 deg.*two non-collinear"):
        fit_static(simulate(KS, 0, schedule=sched))


def test_too_few_epochs():
    sched = ramp_and_hold(directions=[0.0, 90.0], repetitions=1)
    with pytest.raises(DesignError, match="2 epoch.*at least 3"):
        fit_static(simulate(KS, 0, schedule=sched))


def test_nearly_collinear_design_warns():
    sched = ramp_and_hold(directions=[0.0, 0.3, 180.0], repetitions=2)
    with pytest.warns(ConditioningWarning, match="condition number"):
        fit_static(simulate(KS, 0, schedule=sched))


def test_epoch_without_a_baseline_window_is_dropped_with_a_warning():
    sched = ramp_and_hold(baseline=0.1, repetitions=1)
    with pytest.warns(DataWarning, match="dropped 1 epoch.*epoch 0 .*0.2 s baseline window"):
        fit = fit_static(simulate(KS, 0, schedule=sched))
    assert fit.n_epochs == 7


def test_rest_shorter_than_the_baseline_window_is_an_error():
    sched = ramp_and_hold(rest=0.1, repetitions=1)
    with pytest.raises(RecordingError, match="baseline window of epoch 1 .*overlaps the previous epoch"):
        fit_static(simulate(KS, 0, schedule=sched))


def test_summary_names_the_numbers():
    fit = fit_static(simulate(with_ratio(KS, 0.15), 9))
    text = fit.summary()
    assert "40 epochs in 8 directions, 8.0 mm" in text
    assert "Heteronymous feedback: FLAGGED" in text
    assert f"{fit.K[0, 0]:.1f}" in text

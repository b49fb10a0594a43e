"""An empty-handle calibration subtracted from a fit: the hand's own K (B, M) come back, with the
covariances of both recordings added."""

import numpy as np
import pytest

from ident import fit_dynamic, fit_frf, fit_irf, fit_static, subtract_calibration
from ident.robot import satterthwaite_sum_df
from protocols import DesignError, ramp_and_hold, stochastic
from synthetic import LinearSubject, Noise

K_HAND = np.array([[300.0, -30.0], [10.0, 210.0]])
B_HAND, M_HAND = np.eye(2) * 6.0, np.eye(2) * 1.2
# the robot seen at an empty handle: a cable's spring, friction, the handle's mass
K_ROBOT, B_ROBOT, M_ROBOT = np.array([[40.0, 5.0], [5.0, 25.0]]), np.eye(2) * 3.0, np.eye(2) * 0.5


def _pair(schedule, seed):
    noise = Noise(0.2, 20e-6)
    total = LinearSubject(K=K_HAND + K_ROBOT, B=B_HAND + B_ROBOT, M=M_HAND + M_ROBOT, noise=noise)
    empty = LinearSubject(K=K_ROBOT, B=B_ROBOT, M=M_ROBOT, noise=noise)
    return total.simulate(schedule, seed=seed), empty.simulate(schedule, seed=seed + 1)


def test_satterthwaite_of_a_sum():
    assert satterthwaite_sum_df(1.0, 10.0, 1.0, 10.0) == pytest.approx(20.0)
    assert satterthwaite_sum_df(1.0, 10.0, 0.0, 5.0) == pytest.approx(10.0)


@pytest.mark.parametrize("method", ["static", "dynamic", "frf", "irf"])
def test_the_hands_stiffness_comes_back(method):
    zs = []
    for seed in range(8):
        if method == "static":
            total, empty = _pair(ramp_and_hold(repetitions=3, seed=seed), 10 * seed)
            fit, cal = fit_static(total), fit_static(empty)
        else:
            total, empty = _pair(stochastic(rms=0.002, bandwidth=10.0, duration=40.0, seed=seed), 10 * seed)
            f = {"dynamic": fit_dynamic, "frf": fit_frf, "irf": fit_irf}[method]
            fit, cal = f(total), f(empty)
            if method == "irf":
                np.testing.assert_allclose(subtract_calibration(fit, cal).h, fit.h - cal.h)
        hand = subtract_calibration(fit, cal)
        np.testing.assert_allclose(hand.K, fit.K - cal.K)
        np.testing.assert_allclose(hand.K_se, np.hypot(fit.K_se, cal.K_se), rtol=1e-9)
        assert hand.metadata["calibration"] == cal.source
        zs.append((hand.K - K_HAND) / hand.K_se)
        if method != "static":
            assert np.all(np.abs(hand.M - M_HAND) < 4 * hand.M_se)
    z = np.array(zs)
    assert np.all(np.abs(z) < 4), z
    assert 0.6 <= np.sqrt(np.mean(z**2)) <= 1.4  # 32 entry-records; without the calibration's variance ~1.4x


def test_a_calibration_of_another_method_is_refused():
    total, empty = _pair(stochastic(rms=0.002, bandwidth=10.0, duration=40.0, seed=0), 0)
    with pytest.raises(DesignError, match="same method"):
        subtract_calibration(fit_dynamic(total), fit_frf(empty))


@pytest.mark.parametrize("method", ["dynamic", "frf", "irf"])
def test_a_03_kg_handle_and_an_empty_handle_calibration_leave_m_within_2_percent(method):
    """Issue 12's target: a 0.3 kg handle beyond the sensor, removed by --handle-mass 0.3, and a robot
    (spring, friction and the 0.3 kg handle) removed by an empty-handle calibration: the hand's M within 2 %
    of its largest entry either way (60 s, 0.2 N, 20 um). Uncorrected, M is 25 % high."""
    from ident import remove_handle_mass

    fit_with = {"dynamic": fit_dynamic, "frf": fit_frf, "irf": fit_irf}[method]
    sched = stochastic(rms=0.002, bandwidth=10.0, duration=60.0, seed=11)
    noise = Noise(0.2, 20e-6)
    handle = 0.3 * np.eye(2)
    raw = fit_with(LinearSubject(K=K_HAND, B=B_HAND, M=M_HAND + handle, noise=noise).simulate(sched, seed=12))
    assert np.max(np.abs(raw.M - M_HAND)) > 0.2 * np.abs(M_HAND).max()
    hand = remove_handle_mass(raw, 0.3)
    assert np.max(np.abs(hand.M - M_HAND)) < 0.02 * np.abs(M_HAND).max(), hand.M
    total = LinearSubject(K=K_HAND + K_ROBOT, B=B_HAND + B_ROBOT, M=M_HAND + handle, noise=noise).simulate(sched, seed=13)
    empty = LinearSubject(K=K_ROBOT, B=B_ROBOT, M=handle, noise=noise).simulate(sched, seed=14)
    hand = subtract_calibration(fit_with(total), fit_with(empty))
    assert np.max(np.abs(hand.M - M_HAND)) < 0.02 * np.abs(M_HAND).max(), hand.M
    assert np.max(np.abs(hand.K - K_HAND)) < 4 * np.max(hand.K_se)

import json

import numpy as np
import pytest

from ident import Stiffness, fit_static
from protocols import SubjectError, ramp_and_hold
from synthetic import (ArmNoise, ArmSubject, BatchChain, Movement, Muscles, PlanarChain, Reflex, Subject, rk4_step,
                       simulate, solve_muscle_stiffness)
from synthetic.simulator import _lognormal

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("arm")

QUIET = ArmNoise(force_rms=0.0, position_rms=0.0)


def test_default_arm_is_design_md():
    arm = ArmSubject()
    np.testing.assert_allclose(arm.joint_stiffness(), [[15, 6], [6, 16]])
    np.testing.assert_allclose(arm.joint_viscosity(), [[2.3, 0.9], [0.9, 2.4]])
    truth = arm.truth()
    j = arm.chain.jacobian(arm.q0)
    np.testing.assert_allclose(j.T @ np.array(truth["K"]) @ j, arm.joint_stiffness(), atol=1e-9)
    np.testing.assert_allclose(np.linalg.inv(truth["M"]), arm.chain.endpoint_mobility(arm.q0), rtol=1e-9)


def test_reflex_gains_are_the_only_source_of_curl():
    arm = ArmSubject(reflex=Reflex(position_gain=[[2.0, 4.0], [1.0, 3.0]]))
    k = Stiffness(arm.endpoint_stiffness())
    sym = ArmSubject(reflex=Reflex(position_gain=[[2.0, 2.5], [2.5, 3.0]]))
    assert abs(k.curl) > 1.0
    assert Stiffness(sym.endpoint_stiffness()).curl == pytest.approx(0.0, abs=1e-9)
    # joint-space curl R10 - R01 = G10 - G01 maps to K through J^-T . J^-1: same sign as det J^-1 scaling
    j = arm.chain.jacobian(arm.q0)
    assert np.sign(k.curl) == np.sign((1.0 - 4.0) / np.linalg.det(j))


@pytest.fixture(scope="module")
def hold_batch():
    """Three postures, each held and displaced in three directions at two amplitudes, noise-free."""
    postures = [(30.0, 100.0), (45.0, 90.0), (70.0, 60.0)]
    subjects = [ArmSubject(q0=np.radians(p), noise=QUIET, name=f"p{i}",
                           reflex=Reflex(position_gain=[[1.0, 2.0], [0.5, 1.5]])) for i, p in enumerate(postures)]
    sched = ramp_and_hold(directions=[0.0, 90.0, 225.0], amplitude=[0.002, 0.008], repetitions=1, randomize=False)
    return subjects, sched, simulate(subjects, sched, seeds=[0, 1, 2])


def _hold_ends(sched):
    return [int(np.searchsorted(sched.t, e.hold_end)) for e in sched.epochs]


def test_hold_force_is_the_exact_static_force(hold_batch):
    """At the end of each hold the logged force is -J^-T (R + G_p)(q - q0) at the simulated q."""
    subjects, sched, recs = hold_batch
    for s, rec in zip(subjects, recs):
        for i in _hold_ends(sched):
            q = rec.joint_angles[i]
            exact = -np.linalg.solve(s.chain.jacobian(q).T, s.joint_stiffness() @ (q - s.q0))
            np.testing.assert_allclose(rec.force[i], exact, rtol=1e-4, atol=1e-6)


def test_hold_force_is_minus_k_d_to_within_linearisation(hold_batch):
    subjects, sched, recs = hold_batch
    for s, rec in zip(subjects, recs):
        K = np.array(rec.metadata["truth"]["K"])
        errors = {}
        for e, i in zip(sched.epochs, _hold_ends(sched)):
            d = rec.position[i] - rec.position[0]
            rel = np.linalg.norm(rec.force[i] + K @ d) / np.linalg.norm(K @ d)
            errors.setdefault(e.amplitude, []).append(rel)
        small, large = np.mean(errors[0.002]), np.mean(errors[0.008])
        assert large < 0.08 and small < 0.02
        assert 2.5 < large / small < 6.0  # second-order error: four times the amplitude, about four times the error


def test_passive_linkage_conserves_energy():
    chain = BatchChain.stack([PlanarChain.two_link_arm(), PlanarChain.uniform_rods([0.3, 0.3])])
    q = np.array([[0.3, 1.2], [1.0, 0.4]])
    qd = np.array([[2.0, -3.0], [-1.0, 4.0]])

    def energy(q, qd):
        m = chain.dynamics(q, qd)[0]
        return 0.5 * np.einsum("bi,bij,bj->b", qd, m, qd)

    def accel(q, qd):
        m, c = chain.dynamics(q, qd)[:2]
        return np.linalg.solve(m, -c[:, :, None])[:, :, 0]

    e0 = energy(q, qd)
    for _ in range(2000):  # 1 s at 0.5 ms
        q, qd = rk4_step(accel, q, qd, 5e-4, (), (), ())
    np.testing.assert_allclose(energy(q, qd), e0, rtol=1e-8)


def test_two_link_closed_form_is_the_general_dynamics():
    """`BatchChain.dynamics` takes a closed form for two links (the simulator's hot path); it is the n-link
    products' M, c, J, endpoint and endpoint velocity to rounding, for two different chains at random states."""
    chain = BatchChain.stack([PlanarChain.two_link_arm(), PlanarChain.uniform_rods([0.3, 0.35], density=4.0)])
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, qd = rng.uniform(-np.pi, np.pi, (2, 2)), 5.0 * rng.standard_normal((2, 2))
        for fast, general in zip(chain.dynamics(q, qd), chain._dynamics(q, qd)):
            np.testing.assert_allclose(fast, general, rtol=1e-12, atol=1e-12)


def test_three_link_passive_energy():
    chain = BatchChain.stack([PlanarChain.uniform_rods([0.4, 0.3, 0.2])])
    q, qd = np.array([[0.2, 0.7, -0.4]]), np.array([[1.0, -2.0, 3.0]])
    m0 = chain.dynamics(q, qd)[0]
    e0 = 0.5 * qd[0] @ m0[0] @ qd[0]

    def accel(q, qd):
        m, c = chain.dynamics(q, qd)[:2]
        return np.linalg.solve(m, -c[:, :, None])[:, :, 0]

    for _ in range(2000):
        q, qd = rk4_step(accel, q, qd, 5e-4, (), (), ())
    m1 = chain.dynamics(q, qd)[0]
    assert 0.5 * qd[0] @ m1[0] @ qd[0] == pytest.approx(e0, rel=1e-7)


@pytest.fixture(scope="module")
def recovery_batch():
    """Symmetric arm, heteronymous reflex arm, and the isotropic muscle setting of Appendix II."""
    equal = PlanarChain.uniform_rods([0.3, 0.3], density=4.0)
    q_iso = np.radians([40.0, 120.0])
    sol = solve_muscle_stiffness(300.0 * np.eye(2), q_iso, equal)
    assert sol.feasible
    subjects = [
        ArmSubject(name="symmetric"),
        ArmSubject(name="reflex", reflex=Reflex(position_gain=[[0.0, 4.0], [0.0, 0.0]])),
        ArmSubject(name="isotropic", chain=equal, q0=q_iso,
                   muscles=Muscles(stiffness=[sol.rs, sol.re, sol.rt], viscosity=[1.0, 1.0, 1.0])),
    ]
    sched = ramp_and_hold(repetitions=2, seed=9)
    recs = simulate(subjects, sched, seeds=[11, 12, 13])
    return subjects, [fit_static(r) for r in recs], recs


def test_symmetric_arm_recovered_and_not_flagged(recovery_batch):
    _, fits, recs = recovery_batch
    fit, truth = fits[0], np.array(recs[0].metadata["truth"]["K"])
    assert np.all(np.abs(fit.K - truth) < 3 * fit.K_se)
    assert fit.to_dict()["heteronymous_feedback"] is False


def test_heteronymous_reflex_flagged_with_the_right_sign(recovery_batch):
    _, fits, recs = recovery_batch
    fit, truth = fits[1], Stiffness(recs[1].metadata["truth"]["K"])
    out = fit.to_dict()
    assert out["heteronymous_feedback"] is True
    assert np.sign(out["curl"]) == np.sign(truth.curl)
    assert abs(out["curl"] - truth.curl) < 3 * out["curl_se"]


def test_appendix2_isotropic_setting_gives_a_round_ellipse(recovery_batch):
    _, fits, recs = recovery_batch
    truth = Stiffness(recs[2].metadata["truth"]["K"])
    assert truth.ellipse.shape == pytest.approx(1.0, abs=1e-6)
    assert fits[2].stiffness.ellipse.shape < 1.05
    np.testing.assert_allclose(fits[2].stiffness.eigenvalues, 300.0, rtol=0.03)


def test_noise_drift_and_tremor():
    sched = ramp_and_hold(directions=[0.0], repetitions=1, hold=2.0, rest=2.0)
    noisy = ArmSubject(noise=ArmNoise(force_rms=0.2, position_rms=5e-5, tremor_amplitude=0.5, tremor_frequency=9.0))
    drifting = ArmSubject(noise=ArmNoise(force_rms=0.0, position_rms=0.0, drift_rms=0.3, drift_bandwidth=0.2))
    quiet = ArmSubject(noise=QUIET)
    a, b, c = simulate([noisy, drifting, quiet], sched, seeds=[1, 2, 3])
    rest = sched.phase == "rest"
    spectrum = np.abs(np.fft.rfft(a.force[rest, 0] - a.force[rest, 0].mean()))
    freqs = np.fft.rfftfreq(int(rest.sum()), 1 / sched.rate)
    assert abs(freqs[np.argmax(spectrum[freqs > 2]) + np.sum(freqs <= 2)] - 9.0) < 0.5
    assert np.std(b.force[:, 0] - c.force[:, 0]) == pytest.approx(0.3, rel=0.05)
    np.testing.assert_allclose(np.std(a.position[:50] - c.position[:50], axis=0), 5e-5, rtol=0.3)


def test_trial_to_trial_variability_is_lognormal():
    rng = np.random.default_rng(0)
    f = _lognormal(rng, 0.25, 200_000)
    assert f.mean() == pytest.approx(1.0, abs=0.005) and f.std() == pytest.approx(0.25, rel=0.02) and f.min() > 0
    sched = ramp_and_hold(directions=[0.0], repetitions=1)
    recs = simulate([ArmSubject(noise=ArmNoise(stiffness_cv=0.3))] * 2, sched, seeds=[1, 2])
    k1, k2 = (np.array(r.metadata["truth"]["K"]) for r in recs)
    assert not np.allclose(k1, k2)


def test_movement_truth_follows_the_path():
    start = ArmSubject().hand
    target = start + np.array([0.0, 0.1])
    mover = ArmSubject(movement=Movement(target=tuple(target), start=0.6, duration=0.5), noise=QUIET)
    sched = ramp_and_hold(directions=[0.0], repetitions=1)
    rec = mover.simulate(sched, seed=0)
    kt = np.array(rec.metadata["truth"]["K_t"])
    np.testing.assert_allclose(kt[0, 1:].reshape(2, 2), mover.endpoint_stiffness(), rtol=1e-9)
    q_end = mover.chain.inverse_kinematics(target)
    np.testing.assert_allclose(kt[-1, 1:].reshape(2, 2), mover.endpoint_stiffness(q_end), rtol=1e-6)
    np.testing.assert_allclose(rec.position[-1], target, atol=1e-4)  # the robot carries the hand to the target


def test_the_two_link_loop_equals_the_vectorised_one(monkeypatch):
    """`synthetic.two_link` (small two-link batches, subject by subject in floats) against the vectorised loop
    on one batch that has every term: delayed position and velocity reflexes (rectified on one subject, no delay
    on another), tremor, trial-to-trial variability, a soft robot, and a movement (the virtual trajectory moves,
    and the other subjects keep its inverse kinematics' posture). Equal to rounding: positions to 1e-13 m,
    forces to 1e-9 N (the 30 kN/m servo multiplies the hand's 1e-16 m differences)."""
    import synthetic.simulator as sim
    from synthetic import Robot

    start = ArmSubject().hand
    batch = [ArmSubject(reflex=Reflex(position_gain=[[1.0, 2.0], [0.5, 1.5]], velocity_gain=[[0.1, 0.05], [0.0, 0.2]],
                                      delay=0.03, rectify="velocity"),
                        noise=ArmNoise(tremor_amplitude=0.3, tremor_frequency=8.0, stiffness_cv=0.1)),
             ArmSubject(q0=np.radians([30.0, 100.0]), reflex=Reflex(position_gain=[[0.0, 3.0], [0.0, 0.0]], delay=0.0),
                        robot=Robot(stiffness=2000.0, damping=20.0)),
             ArmSubject(movement=Movement(target=tuple(start + [0.02, 0.03]), start=0.3, duration=0.4))]
    sched = ramp_and_hold(directions=[135.0], repetitions=1, hold=0.3, rest=0.3)
    fast = simulate(batch, sched, seeds=[1, 2, 3])
    monkeypatch.setattr(sim, "SCALAR_MAX_SUBJECTS", 0)
    slow = simulate(batch, sched, seeds=[1, 2, 3])
    for a, b in zip(fast, slow):
        np.testing.assert_allclose(a.position, b.position, rtol=0, atol=1e-13)
        np.testing.assert_allclose(a.joint_angles, b.joint_angles, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.force, b.force, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(a.commanded, b.commanded)
        assert np.ptp(a.force[:, 0]) > 0.5  # the perturbation moved the hand: not two equal idle runs
    assert np.abs(fast[2].position[-1] - (start + [0.02, 0.03])).max() < 1e-3  # the movement happened


def test_unstable_reflex_is_reported():
    from synthetic import Robot

    wild = ArmSubject(reflex=Reflex(position_gain=[[-400.0, 0.0], [0.0, -400.0]], delay=0.05), noise=QUIET,
                      robot=Robot(stiffness=50.0, damping=1.0))
    with pytest.raises(SubjectError, match="diverged"):
        wild.simulate(ramp_and_hold(directions=[0.0], repetitions=1))


def test_json_round_trip_and_errors(tmp_path):
    arm = ArmSubject(name="S<1>", reflex=Reflex(position_gain=[[0, 3], [1, 0]], delay=0.03),
                     noise=ArmNoise(tremor_amplitude=0.2), movement=Movement(target=(0.1, 0.4)))
    path = tmp_path / "s.json"
    text = arm.to_json(path)
    back = Subject.from_json(path)
    assert isinstance(back, ArmSubject) and back.to_json() == text
    assert json.loads(text)["type"] == "arm"
    hand = Subject.from_json('{"type": "arm", "posture": {"hand": [0.1, 0.45]}}')
    np.testing.assert_allclose(hand.hand, [0.1, 0.45], atol=1e-12)
    for bad, match in [('{"type": "arm", "muscle": {}}', "unknown key"),
                       ('{"type": "arm", "muscles": {"stiffness": [1, -2, 3]}}', "non-negative"),
                       ('{"type": "arm", "reflex": {"gain": 1}}', "unknown key.*reflex"),
                       ('{"type": "robot"}', "invalid subject 'type'")]:
        with pytest.raises(SubjectError, match=match):
            Subject.from_json(bad)

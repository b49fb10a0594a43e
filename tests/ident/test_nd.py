"""Issue 26: the static, dynamic and cascade fits, the protocols, the subjects and the command line in one
coordinate (a joint: rad, N m) and in space (3 x 3), checked against subjects with known K, B, M.

The frequency family and the time-varying estimators have their own n-D files (test_frequency_nd.py,
test_timevarying_nd.py); the 3-D curl test's calibration is in test_curl_3d.py.
"""

import json

import numpy as np
import pytest

from ident import fit_cascade, fit_dynamic, fit_frf, fit_irf, fit_static
from protocols import DataWarning, Recording, pulses, ramp_and_hold, stochastic
from protocols.quality import warn_on_damage
from reports import main
from synthetic import AnkleSubject, LinearSubject, Noise, subject_from_dict

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("nd")

K1 = [[300.0]]  # N m/rad
K3 = np.array([[300.0, 60.0, 20.0], [30.0, 450.0, -30.0], [20.0, -10.0, 200.0]])  # curl (20, 0, -30) N/m
B3, M3 = np.eye(3) * 6.0 + 0.5, np.eye(3) * 1.5


def _curl3(K):
    """[K32 - K23, K13 - K31, K21 - K12], computed here from the definition (1-based indices)."""
    K = np.asarray(K)
    return np.array([K[2, 1] - K[1, 2], K[0, 2] - K[2, 0], K[1, 0] - K[0, 1]])


def _flipped(rec: Recording) -> Recording:
    """The same record with the force's sign inverted (a sensor read as the force on the limb)."""
    return Recording(t=rec.t, position=rec.position, force=-rec.force, commanded=rec.commanded, epoch=rec.epoch,
                     phase=rec.phase, metadata=rec.metadata)


@pytest.fixture(scope="module")
def joint_stochastic():
    subject = LinearSubject(K=[[150.0]], B=[[1.5]], M=[[0.02]], coordinates="joint", noise=Noise(0.05, 1e-5))
    return subject.simulate(stochastic(rms=0.03, bandwidth=8.0, duration=30.0, dof=1, seed=3), seed=13)


@pytest.fixture(scope="module")
def space_stochastic():
    subject = LinearSubject(K=K3, B=B3, M=M3, noise=Noise(0.2, 20e-6))
    return subject.simulate(stochastic(rms=0.003, bandwidth=8.0, duration=30.0, dof=3, seed=4), seed=14)


# --- static -------------------------------------------------------------------------------------------------

def test_static_joint_recovers_k_and_has_no_curl():
    rec = LinearSubject(K=K1, coordinates="joint", noise=Noise(0.05, 1e-5)).simulate(
        ramp_and_hold(dof=1, amplitude=0.05, repetitions=5, seed=1), seed=2)
    assert rec.dof == 1 and rec.coordinates == "joint" and rec.position.shape[1] == 1
    fit = fit_static(rec)
    assert fit.K.shape == (1, 1)
    assert abs(fit.K[0, 0] - 300.0) < 0.01 * 300.0 and abs(fit.K[0, 0] - 300.0) < 4 * fit.K_se[0, 0]
    out = fit.to_dict()
    assert out["dof"] == 1 and out["coordinates"] == "joint" and np.shape(out["K"]) == (1, 1)
    assert "curl" not in out and "heteronymous_feedback" not in out
    text = fit.summary()
    assert "N m/rad" in text and "N/m" not in text.replace("N m/rad", "")


def test_static_space_recovers_k_and_its_curl_vector():
    rec = LinearSubject(K=K3, noise=Noise(0.1, 20e-6)).simulate(
        ramp_and_hold(dof=3, directions="diagonals", repetitions=3, seed=1), seed=5)
    fit = fit_static(rec)
    assert fit.K.shape == (3, 3)
    err = np.abs(fit.K - K3)
    assert np.all(err < 0.03 * np.abs(K3).max()) and np.all(err < 4 * fit.K_se), (fit.K, fit.K_se)
    curl = np.asarray(fit.curl)
    assert curl.shape == (3,) and np.allclose(curl, _curl3(fit.K))
    assert np.all(np.abs(curl - _curl3(K3)) < 4 * np.asarray(fit.curl_se)), (curl, fit.curl_se)
    p, ci = fit.curl_test(0.05)
    assert p <= 1 / 4000 and np.shape(ci) == (3, 2)  # a curl of 36 N/m: p at the floor of 4000 simulated draws
    out = json.loads(json.dumps(fit.to_dict()))
    assert out["dof"] == 3 and np.shape(out["K"]) == (3, 3) and np.shape(out["curl"]) == (3,)
    assert "ellipsoid" in out and "ellipse" not in out
    ka = (fit.K - fit.K.T) / 2
    ratio = np.linalg.norm(ka) / np.linalg.norm(fit.K - ka)
    assert out["antisym_ratio"] == pytest.approx(ratio, rel=1e-9) and 0.03 < ratio < 0.05
    assert out["heteronymous_feedback"] is False  # significant, but under the 5 % size that is reported as one


# --- dynamic ------------------------------------------------------------------------------------------------

def test_dynamic_recovers_k_b_m_in_a_joint(joint_stochastic):
    fit = fit_dynamic(joint_stochastic)
    for name, truth in (("K", 150.0), ("B", 1.5), ("M", 0.02)):
        est, se = getattr(fit, name)[0, 0], getattr(fit, f"{name}_se")[0, 0]
        assert abs(est - truth) < 0.03 * truth and abs(est - truth) < 4 * se, (name, est, se)
    text = fit.summary()
    assert "N m/rad" in text and "N m s/rad" in text and "kg m^2" in text


def test_dynamic_recovers_k_b_m_in_space(space_stochastic):
    fit = fit_dynamic(space_stochastic)
    for name, truth in (("K", K3), ("B", B3), ("M", M3)):
        est = getattr(fit, name)
        assert est.shape == (3, 3)
        assert np.all(np.abs(est - truth) < 0.03 * np.abs(truth).max()), (name, est)
    assert np.all(np.abs(fit.K - K3) < 4 * fit.K_se)


# --- the force sign -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["dynamic", "frf", "irf"])
def test_an_inverted_force_sign_is_named(joint_stochastic, method):
    """With the force read as the force on the limb, K, B and the inertia all come out negative by many SEs;
    every continuous fit says so (issue 26: the sign convention of a joint's torque)."""
    fitter = {"dynamic": fit_dynamic, "frf": fit_frf, "irf": fit_irf}[method]
    with pytest.warns(DataWarning, match="--force-sign -1"):
        fitter(_flipped(joint_stochastic))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)
        fitter(joint_stochastic)  # the right sign: no warning


# --- cascade ------------------------------------------------------------------------------------------------

def test_cascade_separates_an_ankles_intrinsic_and_reflex_pathways():
    """The ankle subject (Kearney et al.'s parallel cascade: intrinsic K, B, I and a delayed, rectified
    velocity reflex through a second-order low-pass) under a PRBS: the intrinsic K within 3 %, the delay
    found, the reflex's share of the variance substantial."""
    subject = AnkleSubject(K=150.0, B=1.5, I=0.02, reflex_gain=30.0, reflex_delay=0.04, reflex_corner=3.5,
                           reflex_damping=0.7)
    rec = subject.simulate(stochastic(rms=0.03, bandwidth=15.0, duration=60.0, kind="prbs", dof=1, seed=2), seed=9)
    fit = fit_cascade(rec, nonlinearity="rectify")
    K_i = fit.matrix("K_i")[0, 0]
    assert abs(K_i - 150.0) < 0.03 * 150.0, K_i
    assert abs(fit.delay - 0.04) <= 0.0025, fit.delay
    assert fit.vaf["total"] > fit.vaf["intrinsic_only"] + 5.0, fit.vaf


def test_the_ankle_subject_round_trips_through_json():
    subject = AnkleSubject(K=120.0, reflex_gain=10.0, posture=0.1, background_torque=-3.0)
    back = subject_from_dict(json.loads(json.dumps(subject.to_dict())))
    assert isinstance(back, AnkleSubject) and back.to_dict() == subject.to_dict()
    sched = pulses(count=4, seed=1)
    a, b = subject.simulate(sched, seed=3), back.simulate(sched, seed=3)
    assert np.array_equal(a.force, b.force) and a.coordinates == "joint"


# --- protocols and data quality -----------------------------------------------------------------------------

def test_ramp_and_hold_directions_in_space_and_for_a_joint():
    axes = ramp_and_hold(dof=3, directions="axes", repetitions=1, randomize=False)
    diag = ramp_and_hold(dof=3, directions="diagonals", repetitions=1, randomize=False)
    joint = ramp_and_hold(dof=1, amplitude=0.05, repetitions=1, randomize=False)
    for sched, n_dir in ((axes, 6), (diag, 8), (joint, 2)):
        holds = [sched.displacement[sched.epoch == e].max(axis=0) - sched.displacement[sched.epoch == e].min(axis=0)
                 for e in np.unique(sched.epoch[sched.epoch >= 0])]
        assert len(holds) == n_dir
    peak = [np.abs(diag.displacement[diag.epoch == e]).max(axis=0) for e in range(8)]
    assert np.allclose(peak, 0.008 / np.sqrt(3), rtol=1e-6)  # every diagonal moves all three axes equally


def test_prbs_switch_transients_are_not_spikes_and_a_planted_one_is():
    """REKLAB's ankle torques carry a smooth 5 ms bump at every PRBS switch; a spike is a 1-8 sample
    excursion out and back. The simulated ankle's PRBS record is clean; one damaged sample is named."""
    import warnings

    subject = AnkleSubject(reflex_gain=10.0, noise=Noise(0.01, 1e-6))
    rec = subject.simulate(stochastic(rms=0.03, bandwidth=40.0, duration=20.0, kind="prbs", dof=1, seed=5), seed=6)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)
        warn_on_damage(rec, "ankle")
    force = np.array(rec.force)
    force[7000, 0] += 0.3 * np.ptp(force)
    damaged = Recording(t=rec.t, position=rec.position, force=force, commanded=rec.commanded,
                        metadata=rec.metadata)
    with pytest.warns(DataWarning, match=r"force x has 1 isolated spike\(s\).* N m at t = "):
        warn_on_damage(damaged, "ankle")


# --- the command line ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("dof, figure", [(1, "stiffness.png"), (3, "ellipsoid.png")])
def test_demo_in_one_and_three_coordinates(tmp_path, capsys, dof, figure):
    out = tmp_path / f"demo{dof}"
    assert main(["demo", "--dof", str(dof), "--out", str(out)]) == 0
    fit = json.loads((out / "fit.json").read_text())
    truth = np.array(json.loads((out / "recording.json").read_text())["truth"]["K"])
    K = np.array(fit["K"])
    assert fit["dof"] == dof and K.shape == (dof, dof) == truth.shape
    assert np.all(np.abs(K - truth) < 0.03 * np.abs(truth).max())
    assert (out / figure).stat().st_size > 10_000
    unit = "N m/rad" if dof == 1 else "N/m"
    assert unit in (out / "summary.txt").read_text()


def test_protocol_commands_in_one_and_three_coordinates(tmp_path):
    assert main(["protocol", "pulses", "--count", "5", "-o", str(tmp_path / "p.csv")]) == 0
    assert main(["protocol", "ramp-hold", "--dof", "3", "--directions", "diagonals", "-o",
                 str(tmp_path / "r.json")]) == 0
    assert main(["protocol", "stochastic", "--dof", "1", "--duration", "5", "-o", str(tmp_path / "s.csv")]) == 0
    import pandas as pd

    r = json.loads((tmp_path / "r.json").read_text())
    assert r.get("dof", 3) == 3
    s = pd.read_csv(tmp_path / "s.csv", comment="#")
    p = pd.read_csv(tmp_path / "p.csv", comment="#")
    assert "x_cmd" in s.columns and "y_cmd" not in s.columns and "x_cmd" in p.columns and "y_cmd" not in p.columns


# --- variants, calibration and handle mass in one and three coordinates ------------------------------------

@pytest.mark.parametrize("variant", ["symmetric", "pd", "tls", "huber"])
def test_static_variants_recover_a_spring_like_k_in_space_and_a_joint(variant):
    ks = (K3 + K3.T) / 2  # spring-like, so every variant's target is the truth
    for K, sched, noise in ((ks, ramp_and_hold(dof=3, directions="diagonals", repetitions=3, seed=1), Noise(0.1, 2e-6)),
                            (np.array(K1), ramp_and_hold(dof=1, amplitude=0.05, repetitions=6, seed=1),
                             Noise(0.05, 1e-6))):
        coords = "joint" if K.shape == (1, 1) else "endpoint"
        rec = LinearSubject(K=K, coordinates=coords, noise=noise).simulate(sched, seed=7)
        fit = fit_static(rec, variant=variant)
        assert fit.K.shape == K.shape
        assert np.all(np.abs(fit.K - K) < 0.03 * np.abs(K).max()), (variant, fit.K)


@pytest.mark.parametrize("variant", ["constrained", "robust"])
def test_dynamic_variants_in_a_joint_and_in_space(variant, joint_stochastic):
    """Neither variant takes the command as instrument, so the space record has 2 um of encoder noise (at 20 um
    the fit rightly warns of the bias it corrects)."""
    space = LinearSubject(K=K3, B=B3, M=M3, noise=Noise(0.2, 2e-6)).simulate(
        stochastic(rms=0.003, bandwidth=8.0, duration=30.0, dof=3, seed=4), seed=14)
    for rec, K in ((joint_stochastic, np.array([[150.0]])), (space, K3)):
        fit = fit_dynamic(rec, variant=variant)
        target = (K + K.T) / 2 if variant == "constrained" else K  # constrained: Ks >= 0 and the fit of Ks
        err = fit.K - K if variant == "robust" else (fit.K + fit.K.T) / 2 - target
        assert np.all(np.abs(err) < 0.03 * np.abs(K).max()), (variant, fit.K)


def test_handle_mass_and_calibration_in_a_joint(joint_stochastic):
    from ident import remove_handle_mass, subtract_calibration

    fit = fit_dynamic(joint_stochastic)
    lighter = remove_handle_mass(fit, 0.005)
    assert lighter.M[0, 0] == pytest.approx(fit.M[0, 0] - 0.005) and np.array_equal(lighter.K, fit.K)
    empty = LinearSubject(K=[[1e-3]], B=[[1e-3]], M=[[0.004]], coordinates="joint", noise=Noise(0.05, 1e-5)).simulate(
        stochastic(rms=0.03, bandwidth=8.0, duration=30.0, dof=1, seed=8), seed=18)
    net = subtract_calibration(fit, fit_dynamic(empty))
    assert net.M[0, 0] == pytest.approx(0.02 - 0.004, abs=4 * net.M_se[0, 0])
    assert net.K_se[0, 0] > fit.K_se[0, 0]  # the calibration's uncertainty is added

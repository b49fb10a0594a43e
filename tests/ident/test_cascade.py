"""The intrinsic/reflex cascade on recordings of its own model (tests/ident/cascade_cases.py): recovery, calibrated
standard errors and delay interval, the curl attributed to its pathway, the nonlinearity, and refusals."""

import json

import numpy as np
import pytest
from scipy import stats

from ident import fit_cascade
from protocols import DesignError, Recording, ramp_and_hold, stochastic
from synthetic import ArmSubject, LinearSubject, Reflex
from tests.ident.cascade_cases import BR, KI, KR, cascade_recording

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("cascade")


def _rel(est, truth):
    return float(np.abs(np.asarray(est) - truth).max() / np.abs(truth).max())


@pytest.mark.parametrize("seed", [0, 1])
def test_recovers_both_pathways_the_delay_and_where_the_curl_is(seed):
    rec = cascade_recording(seed, duration=40.0, delay=0.034)
    fit = fit_cascade(rec)
    assert _rel(fit.matrix("K_i"), KI) < 0.05
    assert _rel(fit.matrix("K_r"), KR) < 0.10
    assert abs(fit.delay - 0.034) < 0.003
    assert fit.delay_ci[0] <= fit.delay <= fit.delay_ci[1]
    d = fit.to_dict()
    assert d["curl_source"] == "reflex" and d["heteronymous_feedback"]
    assert d["intrinsic"]["curl_p"] > 0.001 and d["reflex"]["curl_p"] < 1e-6
    np.testing.assert_allclose(d["K"], fit.matrix("K_i") + fit.matrix("K_r"))
    assert "all in the reflex pathway (delay 34 ms)" in fit.summary()


@pytest.fixture(scope="module")
def repeats():
    """40 fits of 20 s records, white force noise, the delay and every coefficient estimated: z-scores
    against the truth."""
    z, zd, curl_i = [], [], []
    for seed in range(40):
        fit = fit_cascade(cascade_recording(seed, duration=20.0))
        z.append(np.r_[((fit.matrix("K_i") - KI) / fit.matrix_se("K_i")).ravel(),
                       ((fit.matrix("K_r") - KR) / fit.matrix_se("K_r")).ravel(),
                       ((fit.matrix("B_r") - BR) / fit.matrix_se("B_r")).ravel()])
        half = (fit.delay_ci[1] - fit.delay_ci[0]) / 2
        zd.append((fit.delay - 0.030) / (half / stats.t.ppf(0.975, fit.df)))
        c = fit.curl_of("intrinsic")
        curl_i.append(c["curl"] / c["curl_se"])
    return np.array(z), np.array(zd), np.array(curl_i)


def test_standard_errors_are_calibrated(repeats):
    """Each entry's z RMS within [0.7, 1.3] (about +/- 2.7 SD of an RMS over 40 draws): leaving the delay's
    uncertainty out of the covariance gave 1.65 for Kyy (intrinsic and reflex); the delay's interval
    likewise (from the profile's curvature without HAC it gave 2.05)."""
    z, zd, _ = repeats
    rms = np.sqrt(np.mean(z**2, axis=0))
    assert rms.min() > 0.7 and rms.max() < 1.3, rms
    assert np.abs(z.mean(axis=0)).max() < 0.6  # unbiased: a mean of 40 z's has SD 0.16
    assert 0.7 < np.sqrt(np.mean(zd**2)) < 1.35


@pytest.mark.filterwarnings("ignore:.*poorly separated:protocols.errors.DataWarning")  # the plain fit's, here
def test_the_second_pass_runs_for_low_frequency_noise_only():
    """GLS for noise with more power at low frequencies than in the band (5 Hz noise: the AR model's density
    at 0 Hz hundreds of times its band minimum), not for white force noise (low-passed at the cutoff: about
    3.6) nor when asked not to."""
    from ident.timedomain.cascade import NOISE_COLOUR_MIN, _colour, _noise_ar_of

    coloured = cascade_recording(5, duration=20.0, force_rms=0.4, noise_bandwidth=5.0)
    assert "GLS: prewhitened by an AR(" in fit_cascade(coloured, reflex_terms="both").cov_type
    assert "GLS" not in fit_cascade(coloured, reflex_terms="both", prewhiten=False).cov_type
    assert "GLS" not in fit_cascade(cascade_recording(5, duration=20.0), reflex_terms="both").cov_type
    rng = np.random.default_rng(0)
    e = rng.normal(size=(20000, 2))
    assert _noise_ar_of(e).size == 0 and _colour(np.zeros(0), 20.0, 200.0) == 1.0
    red = e.copy()
    for t in range(1, red.shape[0]):  # AR(1), rho 0.9: density at 0 Hz (1 + 0.9)^2 / (1 - 0.9)^2 = 361 times
        red[t] += 0.9 * red[t - 1]    # that at Nyquist
    ar = _noise_ar_of(red)
    assert ar.size >= 1 and abs(ar[0] - 0.9) < 0.02
    assert 300 < _colour(ar, 100.0, 200.0) < 430 and _colour(-ar, 100.0, 200.0) < NOISE_COLOUR_MIN


def test_symmetric_intrinsic_curl_is_not_significant(repeats):
    """Hogan: the intrinsic K is spring-like here, so its curl's z is standard normal over the repeats."""
    _, _, curl_i = repeats
    assert 0.7 < np.sqrt(np.mean(curl_i**2)) < 1.3
    assert np.mean(np.abs(curl_i) > 1.96) < 0.15


def test_no_reflex_gives_a_reflex_stiffness_within_2_se_of_zero():
    z = []
    for seed in range(6):
        fit = fit_cascade(cascade_recording(seed, duration=20.0, Kr=np.zeros((2, 2)), Br=np.zeros((2, 2))),
                          delay=0.030, reflex_terms="both")
        z.append((fit.matrix("K_r") / fit.matrix_se("K_r")).ravel())
        assert fit.to_dict()["curl_source"] == "none"
    z = np.array(z)
    assert np.mean(np.abs(z) < 2) > 0.85 and np.abs(z).max() < 3.5


def test_rectified_reflex_needs_its_nonlinearity():
    """On a half-wave-rectified velocity reflex the linear model leaves force unexplained and biases B_r."""
    rec = cascade_recording(3, duration=30.0, rectify=True)
    rect, lin = fit_cascade(rec, nonlinearity="rectify"), fit_cascade(rec, nonlinearity="linear")
    assert _rel(rect.matrix("B_r"), BR) < 0.15
    assert _rel(lin.matrix("B_r"), BR) > 0.3
    assert rect.vaf["reflex"] > lin.vaf["reflex"] + 4
    assert rect.to_dict()["reflex"]["nonlinearity"] == "rectify"
    bare = Recording(t=rec.t, position=rec.position, force=rec.force, commanded=rec.commanded, phase=rec.phase)
    with pytest.raises(DesignError, match="rectify works on joint stretch velocities"):
        fit_cascade(bare, nonlinearity="rectify")


def test_rectified_reflex_vaf_matches_its_true_share():
    """The pathways' VAF (each against the force the other leaves) within 2 points of the same quantity
    computed from the true pathway forces, filtered as the fit filters (30 Hz); the linear model's is 10
    points lower. Force noise 0.5 N and no encoder noise: encoder noise enters the fit's measured regressors
    (through M times its acceleration), which the true forces do not carry, and lowered the fitted VAF by
    3.5 points at 20 um."""
    from ident.kinematics import filtered_kinematics

    rec, f_i, f_r = cascade_recording(5, duration=30.0, rectify=True, parts=True, position_rms=0.0, force_rms=0.5)
    fit = fit_cascade(rec, nonlinearity="rectify")
    assert fit_cascade(rec, nonlinearity="linear").vaf["reflex"] < fit.vaf["reflex"] - 5
    filt = lambda z: filtered_kinematics(rec.t, z, None, cutoff=30.0)[0][500:-500]  # noqa: E731
    y, fi, fr = filt(rec.force), filt(f_i), filt(f_r)

    def vaf(target, pred):
        target, pred = target - target.mean(0), pred - pred.mean(0)
        return 100 * (1 - np.sum((target - pred) ** 2) / np.sum(target**2))

    assert abs(fit.vaf["reflex"] - vaf(y - fi, fr)) < 2
    assert abs(fit.vaf["intrinsic"] - vaf(y - fr, fi)) < 2
    assert abs(fit.vaf["total"] - vaf(y, fi + fr)) < 2


def test_ramp_and_hold_and_slow_perturbations_are_refused():
    subject = LinearSubject(K=[[300, 0], [0, 200]], B=[[5, 0], [0, 5]], M=[[1.5, 0], [0, 1.5]])
    rh = subject.simulate(ramp_and_hold(directions=4, repetitions=2, seed=1), seed=1)
    with pytest.raises(DesignError, match="ramp-and-hold recording .* cannot separate the intrinsic and reflex"):
        fit_cascade(rh)
    slow = subject.simulate(stochastic(0.003, 1.0, 30.0, seed=2), seed=2)
    with pytest.raises(DesignError, match="too slow to separate the intrinsic and reflex pathways"):
        fit_cascade(slow)


def test_arm_truth_splits_into_pathways():
    arm = ArmSubject(reflex=Reflex(position_gain=[[4.0, 6.0], [1.0, 4.0]], velocity_gain=[[0.2, 0], [0, 0.2]],
                                   delay=0.03, rectify="velocity"))
    tr = arm.truth()
    np.testing.assert_allclose(np.add(tr["K_intrinsic"], tr["K_reflex"]), tr["K"], atol=1e-9)
    np.testing.assert_allclose(np.add(tr["B_intrinsic"], tr["B_reflex"]), tr["B"], atol=1e-9)
    assert tr["reflex_delay_s"] == 0.03 and tr["reflex_rectify"] == "velocity"
    ka = np.subtract(tr["K_reflex"], np.transpose(tr["K_reflex"]))
    assert abs(ka[1, 0]) > 1 and np.allclose(tr["K_intrinsic"], np.transpose(tr["K_intrinsic"]))
    from protocols import SubjectError

    with pytest.raises(SubjectError, match="reflex.rectify"):
        Reflex(rectify="position")


def test_cli_cascade_json(tmp_path, capsys):
    from protocols import write_recording
    from reports import main

    path = write_recording(cascade_recording(0, duration=20.0), tmp_path / "st.csv")
    out = tmp_path / "c.json"
    assert main(["fit", str(path), "--method", "cascade", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert {"K", "K_se", "B", "B_se", "M", "M_se", "curl", "curl_se", "curl_p", "antisym_ratio"} <= set(d["intrinsic"])
    assert {"K", "K_se", "B", "B_se", "delay_s", "delay_ci_s", "curl", "curl_se", "curl_p", "antisym_ratio",
            "nonlinearity"} <= set(d["reflex"])
    assert set(d["vaf"]) == {"total", "intrinsic", "reflex", "intrinsic_only"} and d["curl_source"] == "reflex"
    assert d["method"] == "cascade" and d["options"]["reflex_nonlinearity"] is None
    capsys.readouterr()
    assert main(["fit", str(path), "--method", "cascade", "--reflex-delay", "0.03", "--reflex-nonlinearity", "poly3",
                 "--format", "json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["reflex"]["delay_s"] == pytest.approx(0.03) and d["reflex"]["nonlinearity"] == "poly3"
    assert main(["fit", str(path), "--method", "cascade", "--reflex-delay", "0.03", "--report", str(tmp_path / "r")]) == 0
    html = (tmp_path / "r" / "report.html").read_text()
    assert "The two pathways: stiffness ellipses and curls, and force impulse responses" in html
    assert "all in the reflex pathway" in html


@pytest.mark.filterwarnings("ignore:.*poorly separated:protocols.errors.DataWarning")  # honest here: a weak split
@pytest.mark.filterwarnings("ignore:.*delay is not determined:protocols.errors.DataWarning")  # and a weak reflex
@pytest.mark.filterwarnings("ignore:.*terms are not determined:protocols.errors.DataWarning")
def test_design_predicts_the_reflex_curl_se():
    """`predict_cascade`'s reflex curl SE against the spread of 40 fits of the same protocol (delay given and the
    reflex's true terms, as the design assumes): within 25 %. Measured 2.94 against 2.61 N/m; a design that
    fitted both terms predicts about 11. (Ignoring the encoder noise predicts 2.11, which this bound does not
    catch with a position reflex alone; with both terms it gave 7.0 against 11.)"""
    from ident.design import NoiseModel
    from ident.timedomain.cascade_design import predict_cascade
    from tests.ident.cascade_cases import BI, M

    kr = np.array([[40.0, -20.0], [20.0, 60.0]])
    des = predict_cascade(KI, NoiseModel(force_rms=0.2), B=BI, M=M, K_reflex=kr, duration=10.0, delay=0.030)
    recs = [cascade_recording(seed, duration=10.0, Kr=kr, Br=np.zeros((2, 2))) for seed in range(80)]
    # the design's fits keep the nominal reflex's terms (position only here), as the fit's auto selection does
    curls = [fit_cascade(rec, delay=0.030, reflex_terms="position").curl_of("reflex")["curl"] for rec in recs[:40]]
    assert abs(des.curl_se / np.std(curls, ddof=1) - 1) < 0.25, (des.curl_se, np.std(curls, ddof=1))
    # With the delay and the terms estimated (the fit's default) this weak reflex is found less often than the
    # delay-given design says (1.0): on these short records the data often cannot tell a position reflex from a
    # velocity one, and the fit keeps both terms (46 of the 80 here), with larger SEs. The estimate_delay
    # design, the rejection rate of 80 simulated fits of its own generator fitted the same way, predicts the
    # rate of 80 fits of this one within 0.2, 2.6 times the SD of the difference of two such rates (0.08);
    # measured 0.75 against 0.70. The delay-given design is 0.30 off.
    rate = np.mean([fit_cascade(rec).curl_of("reflex")["curl_p"] < 0.05 for rec in recs])
    est = predict_cascade(KI, NoiseModel(force_rms=0.2), B=BI, M=M, K_reflex=kr, duration=10.0, delay=0.030,
                          estimate_delay=True, draws=80, seed=10_000)
    assert est.delay_estimated and len(est.draws) == 80 and est.to_dict()["nominal_curl"] == 40.0
    assert abs(est.power(40.0) - rate) < 0.2, (est.power(40.0), rate)
    assert des.power(40.0) - rate > 0.2  # the delay-given design fails this bound
    assert 0 < est.power_se(40.0) < 0.06
    with pytest.raises(DesignError, match="nominal reflex's curl 40 N/m only"):
        est.power(60.0)
    slow = predict_cascade(KI, NoiseModel(force_rms=0.2), bandwidth=1.0, duration=10.0)
    assert not slow.separable and slow.power(40.0) == 0.0
    with pytest.raises(DesignError, match="needs the nominal reflex"):
        predict_cascade(KI, NoiseModel(force_rms=0.2), duration=10.0, estimate_delay=True)


def test_design_cascade_command(tmp_path, capsys):
    from reports import main

    out = tmp_path / "d.json"
    assert main(["design", "--cascade", "--duration", "10", "--force-noise", "0.2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "reflex curl SE" in text and "bandwidth needed for power 0.9 at every delay of 25-40 ms" in text
    d = json.loads(out.read_text())
    assert {"cascade", "bandwidths", "bandwidth_needed_hz", "predicted_power"} <= set(d)
    powers = [r["min_power"] for r in d["bandwidths"]]
    assert powers == sorted(powers)  # wider bands separate a 25-40 ms reflex better
    assert main(["design", "--cascade", "--directions", "8"]) == 2
    assert "applies to ramp-and-hold designs" in capsys.readouterr().err
    assert main(["design", "--cascade", "--duration", "10", "--force-noise", "0.2", "--estimate-delay", "--draws", "3",
                 "--json", str(out), "--force"]) == 0
    text = capsys.readouterr().out
    assert "estimated by the fit, 3 simulated fits" in text and "the bandwidth table assumes the delay given" in text
    d = json.loads(out.read_text())
    assert d["cascade"]["delay_estimated"] and d["cascade"]["draws"] == 3 and d["bandwidths"] is None
    assert 0 <= d["predicted_power_se"] <= 0.5 and "(binomial SE)" in text
    assert np.allclose(np.subtract(d["K_reflex_nominal"], np.transpose(d["K_reflex_nominal"]))[1, 0], d["curl"])
    reflex = tmp_path / "kr.json"
    reflex.write_text(json.dumps({"K": [[40.0, 10.0], [10.0, 60.0]]}))
    assert main(["design", "--cascade", "--estimate-delay", "--reflex-stiffness", str(reflex)]) == 2
    assert "has no curl" in capsys.readouterr().err
    assert main(["design", "--cascade", "--reflex-stiffness", str(reflex)]) == 2
    assert "nominal reflex of --estimate-delay" in capsys.readouterr().err

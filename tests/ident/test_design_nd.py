"""The design in one coordinate (a joint) and in space: the predicted SE of K against the empirical SD of
seeded static fits, and in space the predicted power of the joint F(3, df) curl test (noncentral F, HTZ df)
against the rejection rate of the fit's own curl test. A joint has no curl, and says so."""

import json

import numpy as np
import pytest

from ident import fit_static
from ident.design import (NoiseModel, compare_protocols, htz_df, min_detectable_ratio, predict_static, wald_power)
from protocols import DesignError, ramp_and_hold
from reports import main
from synthetic import LinearSubject, Noise

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("design_nd")

K3 = np.array([[400.0, 30.0, -20.0], [30.0, 300.0, 25.0], [-20.0, 25.0, 250.0]])
SPACE_FITS = 240  # binomial SD of a rejection rate near 0.6: 0.032
JOINT_FITS = 300  # relative SD of an SD estimate: 1 / sqrt(2 (n - 1)) = 0.041


def _simulate(schedule, noise: NoiseModel, K, runs: int, seed0: int, **subject):
    sub = LinearSubject(K=K, noise=Noise(noise.force_rms, noise.position_rms, noise.force_bandwidth,
                                         noise.stiffness_cv), **subject)
    return [fit_static(sub.simulate(schedule, seed=seed0 + r)) for r in range(runs)]


def _curl_matrix(c) -> np.ndarray:
    """The antisymmetric part whose curl [K32 - K23, K13 - K31, K21 - K12] is `c`."""
    return 0.5 * np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])


def test_htz_df_of_one_contrast_is_the_bell_mccaffrey_df():
    from ident.robust import bm_df
    from ident.stiffness import CURL_CONTRASTS

    rng = np.random.default_rng(0)
    for dof in (2, 3):
        d = rng.normal(size=(9, dof))
        om = np.array([np.eye(dof) * rng.uniform(0.5, 2.0) + 0.3 * np.outer(v, v) for v in rng.normal(size=(9, dof))])
        c = np.linalg.inv(d.T @ d)
        for row in (CURL_CONTRASTS[dof][0], np.eye(dof * dof)[0]):
            assert htz_df(d, c, om, row[None])[0] == pytest.approx(bm_df(d, row, om), rel=1e-9)
        eta, expected = htz_df(d, c, om, CURL_CONTRASTS[dof])
        assert eta > 0 and np.all(np.linalg.eigvalsh(expected) > 0)


def test_joint_predicted_se_is_the_sd_of_repeated_static_fits():
    """A joint (N m/rad), + and - steps, torque noise and trial-to-trial gain variability of about equal size:
    the predicted SE of the 1x1 K is the SD of 300 seeded fits within 0.13 (3 SD of the SD; a 1.3-fold error,
    or dropping either noise source, a 1.4-fold one, fails). And there is no curl to test."""
    sched = ramp_and_hold(2, 0.03, repetitions=4, dof=1, seed=0)
    noise = NoiseModel(0.2, None, 1e-4, 0.015)
    des = predict_static(sched, [[40.0]], noise)
    assert des.K_se.shape == (1, 1) and not des.has_curl and des.curl_se is None
    ks = np.array([f.K[0, 0] for f in _simulate(sched, noise, [[40.0]], JOINT_FITS, 5_000, coordinates="joint")])
    assert np.std(ks, ddof=1) / des.K_se[0, 0] == pytest.approx(1.0, abs=0.13)
    assert np.mean(ks) == pytest.approx(40.0, abs=3 * des.K_se[0, 0] / np.sqrt(JOINT_FITS) + 0.01)
    with pytest.raises(DesignError, match="no curl"):
        des.power(0.1)
    with pytest.raises(DesignError, match="no curl"):
        min_detectable_ratio(des)
    row, = compare_protocols({"joint": sched}, [[40.0]], noise, ratio=0.1)
    assert row["power"] is None and row["min_detectable_ratio"] is None and "no curl" in row["note"]
    assert row["K_se_mean"] == pytest.approx(des.K_se[0, 0])


@pytest.fixture(scope="module")
def space_mc():
    """Eight diagonal steps in space, white force and encoder noise, a true curl along a generic direction whose
    predicted power is about 0.6; SPACE_FITS seeded static fits."""
    sched = ramp_and_hold("diagonals", 0.008, repetitions=1, dof=3, seed=0)
    noise = NoiseModel(0.5, None, 2e-5)
    u = np.array([1.0, -0.5, 0.7]) / np.linalg.norm([1.0, -0.5, 0.7])
    null = predict_static(sched, K3, noise)
    from scipy import optimize

    size = optimize.brentq(lambda m: null.power_at(m * u) - 0.6, 0.0, 200.0)
    curl = size * u
    K = K3 + _curl_matrix(curl)
    des = predict_static(sched, K, noise)
    fits = _simulate(sched, noise, K, SPACE_FITS, 70_000)
    return des, curl, fits


def test_space_predicted_se_is_the_sd_of_repeated_static_fits(space_mc):
    """Every entry of the 3x3 K: predicted SE against the SD of 240 fits within 0.2 (4.4 SD) and their mean
    within 0.07 (a 1.3-fold error fails both)."""
    des, _, fits = space_mc
    assert des.K_se.shape == (3, 3) and des.dof == 3 and des.curl_cov.shape == (3, 3)
    sd = np.std([f.K for f in fits], axis=0, ddof=1)
    ratio = sd / des.K_se
    assert np.all(np.abs(ratio - 1.0) < 0.2), ratio
    assert ratio.mean() == pytest.approx(1.0, abs=0.07), ratio
    # the curl components' covariance is that of the fitted curls
    curls = np.array([f.curl for f in fits])
    np.testing.assert_allclose(np.std(curls, axis=0, ddof=1) / des.curl_se, 1.0, atol=0.2)


def test_space_power_is_the_rejection_rate_of_the_fits_joint_curl_test(space_mc):
    """The design's noncentral-F power of the joint test of Ka = 0 (at 8 epochs its df is about 3) is the fit's
    own test's rejection rate within 3 binomial SD; the large-sample chi2(3) power, which ignores the df, is not."""
    des, curl, fits = space_mc
    predicted = des.power_at(curl)
    assert predicted == pytest.approx(0.6, abs=1e-6)
    assert 2.0 < des.curl_df < 5.0
    rejected = np.array([f.curl_test(0.05)[0] < 0.05 for f in fits])
    bound = 3.0 * np.sqrt(predicted * (1.0 - predicted) / SPACE_FITS)
    assert abs(rejected.mean() - predicted) < bound, (rejected.mean(), predicted)
    naive = wald_power(curl, des.curl_cov, np.inf)
    assert abs(rejected.mean() - naive) > bound, (rejected.mean(), naive)
    # the ratio form: the least favourable direction is the weakest, and power grows with the ratio
    r = des.curl_for_ratio(1.0)
    assert des.power(0.01) < des.power(0.02) < des.power(0.04)
    assert des.power(np.linalg.norm(curl) / r) <= predicted + 1e-9
    assert des.power(0.0) == pytest.approx(0.05)


def test_design_command_in_one_and_three_coordinates(tmp_path, capsys):
    from tests.reports.test_cli import _one_line_error

    k1, k3, bad = tmp_path / "k1.json", tmp_path / "k3.json", tmp_path / "bad.json"
    k1.write_text(json.dumps({"K": [[40.0]]}))
    k3.write_text(json.dumps({"K": K3.tolist()}))
    out = tmp_path / "d.json"
    assert main(["design", "--stiffness", str(k1), "--repetitions", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "N m/rad" in text and "no curl to test" in text and "+/- steps x 3 reps, 0.03 rad" in text
    obj = json.loads(out.read_text())
    assert obj["dof"] == 1 and obj["coordinates"] == "joint" and obj["protocols"][0]["power"] is None
    assert main(["design", "--stiffness", str(k3), "--repetitions", "2", "--json", str(out), "--force",
                 "--plot", str(tmp_path / "p.png")]) == 0
    text = capsys.readouterr().out
    assert "joint F(3, df) test" in text and "6 axes x 2 reps, 8 mm" in text
    row = json.loads(out.read_text())["protocols"][0]
    assert len(row["curl_se"]) == 3 and 0.05 < row["power"] <= 1 and row["repetitions_needed"] >= 1
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    for K in ([[1, 2, 3], [4, 5, 6]], np.eye(4).tolist(), [[1.0, float("nan")], [0.0, 1.0]], "stiff"):
        bad.write_text(json.dumps({"K": K}))
        assert main(["design", "--stiffness", str(bad)]) == 2
        _one_line_error(capsys, "bad.json: 'K' must be a finite 1x1, 2x2 or 3x3 matrix")
    assert main(["design", "--stiffness", str(k1), "--plot", str(tmp_path / "q.png")]) == 2
    _one_line_error(capsys, "no curl")
    assert main(["design", "--stiffness", str(k3), "--optimal", "8"]) == 2
    _one_line_error(capsys, "--optimal designs directions in the plane")
    sched = tmp_path / "s.csv"
    assert main(["protocol", "ramp-hold", "--directions", "4", "-o", str(sched)]) == 0
    capsys.readouterr()
    assert main(["design", "--stiffness", str(k3), "--protocol", str(sched)]) == 2
    _one_line_error(capsys, "moves 2 coordinate(s), but K")

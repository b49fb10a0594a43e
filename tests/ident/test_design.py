import json

import numpy as np
import pytest

from ident import fit_dynamic, fit_static
from ident.design import (NoiseModel, min_detectable_ratio, optimal_directions, power, predict_dynamic,
                          predict_static, repetitions_needed)
from protocols import DesignError, multisine, ramp_and_hold
from reports import main
from synthetic import LinearSubject, Noise
from tests.benchmarks.bench_design_mc import validate

KS = np.array([[320.0, -45.0], [-45.0, 210.0]])


def test_monte_carlo_validation_small():
    """The benchmark's Monte Carlo with 150 runs: wide enough for chance, narrow enough to fail a wrong formula
    (dropping the baseline window's noise is a 50 % error in SE; ignoring noise colour, several-fold; with
    trial-to-trial variability the reported SE is 1.16-1.8 times the true SD, which the power must include).
    The 40-epoch protocol (cv 0.1) is left to the benchmark; the next test checks the power under gain
    variability more tightly."""
    for row in validate(150, seed0=7, which=range(4)):
        assert row["empirical_sd"] / row["predicted_se"] == pytest.approx(1.0, abs=0.15), row
        assert row["reported_se"] / row["predicted_reported_se"] == pytest.approx(1.0, abs=0.1), row
        assert abs(row["rejection_rate"] - row["predicted_power"]) < 0.12, row


def test_design_power_is_the_exact_tests_rejection_rate_under_gain_variability():
    """Stiffness CV 0.1, 8 epochs, a true curl of 2 predicted SDs: the design's power (the estimator's exact
    test, about 0.50) is the rejection rate of 400 simulated experiments within 0.075 (3 binomial SD). The
    noncentral-t approximation, which assumed the Bell-McCaffrey t test, predicts 0.39: outside."""
    from tests.benchmarks.bench_design_mc import simulate

    sched = ramp_and_hold(8, 0.008, repetitions=1, seed=0)
    noise = NoiseModel(0.1, None, 2e-5, 0.1)
    delta = 2.0 * predict_static(sched, KS, noise).curl_se
    K = KS + np.array([[0.0, -delta / 2], [delta / 2, 0.0]])  # curl = Kyx - Kxy = delta
    des = predict_static(sched, K, noise)
    _, _, rejected = simulate(sched, noise, K, 400, seed0=31_000)
    assert des.power_at(delta) == pytest.approx(rejected.mean(), abs=0.075)
    approx = power(delta, des.curl_se, des.curl_df, reported_se=des.reported_se, variance_df=des.variance_df)
    assert abs(approx - rejected.mean()) > 0.075, (approx, rejected.mean())


def test_white_noise_prediction_is_the_estimators_formula():
    sched = ramp_and_hold(8, 0.008, repetitions=2, seed=0)
    des = predict_static(sched, KS, NoiseModel(0.1, None, 0.0))
    d = np.array([[e.amplitude * np.cos(np.radians(e.direction_deg)), e.amplitude * np.sin(np.radians(e.direction_deg))]
                  for e in sched.epochs])
    n_hold, n_base = 250, 200
    sigma = 0.1**2 * (1 / n_hold + 1 / n_base) * np.eye(2)
    expected = np.kron(sigma, np.linalg.inv(d.T @ d))
    np.testing.assert_allclose(des.cov, expected, rtol=1e-3, atol=1e-9 * np.abs(expected).max())  # zeros: round-off
    # isotropic, balanced: no leakage, the robust SE's expectation is the SE; the df is the estimator's
    assert des.reported_se == pytest.approx(des.curl_se, rel=1e-9)
    # the estimator's df is Bell-McCaffrey under its estimated working model, so it varies from fit to fit
    # (11-15 here); its median is the design's, computed under the true one
    dfs = [fit_static(LinearSubject(K=KS, noise=Noise(0.1, 0.0)).simulate(sched, seed=s)).curl_df for s in range(20)]
    assert des.curl_df == pytest.approx(np.median(dfs), rel=0.1)
    assert sched.n_epochs - 2 < des.curl_df < 2 * (sched.n_epochs - 2)


def test_power_and_detectable_ratio():
    assert power(0.0, 1.0, 30) == pytest.approx(0.05, abs=1e-9)
    assert power(1.0, 1.0, 30) < power(2.0, 1.0, 30) < power(4.0, 1.0, 30) < 1.0
    des = predict_static(ramp_and_hold(8, repetitions=2, seed=0), KS, NoiseModel())
    r = min_detectable_ratio(des, target=0.9)
    assert des.power(r) == pytest.approx(0.9, abs=1e-4)
    more = predict_static(ramp_and_hold(8, repetitions=8, seed=0), KS, NoiseModel())
    assert more.curl_se == pytest.approx(des.curl_se / 2, rel=0.02)  # SE ~ 1/sqrt(reps)
    # 4x the epochs halve the SE, and the larger df (16 -> 64 epochs) shrinks the t quantile a little more
    assert 0.85 * r / 2 < min_detectable_ratio(more, target=0.9) < r / 2
    reps = repetitions_needed(lambda k: ramp_and_hold(8, repetitions=k, seed=0), KS, NoiseModel(0.5), ratio=0.01)
    assert predict_static(ramp_and_hold(8, repetitions=reps, seed=0), KS, NoiseModel(0.5)).power(0.01) >= 0.9
    assert predict_static(ramp_and_hold(8, repetitions=reps - 1, seed=0), KS, NoiseModel(0.5)).power(0.01) < 0.9


def test_optimal_directions():
    d_opt = np.radians(optimal_directions(6, criterion="D"))
    u = np.column_stack([np.cos(d_opt), np.sin(d_opt)])
    np.testing.assert_allclose(u.T @ u, 3 * np.eye(2), atol=1e-4)  # balanced: D^T D proportional to I
    sigma = np.diag([1.0, 9.0])
    c_opt = np.radians(optimal_directions(6, criterion="curl", sigma=sigma))
    even = np.radians(np.arange(6) * 30.0)

    def curl_var(a):
        uu = np.column_stack([np.cos(a), np.sin(a)])
        c = np.linalg.inv(uu.T @ uu)
        return sigma[0, 0] * c[1, 1] + sigma[1, 1] * c[0, 0]

    assert curl_var(c_opt) < 0.9 * curl_var(even)
    # the analytic optimum of this sigma: D^T D = (n/2) [[1 + z, 0], [0, 1 - z]] minimises
    # (1 + z + 9 (1 - z)) / (1 - z^2) at z = 1/2, a variance 0.8 of the balanced design's
    assert curl_var(c_opt) == pytest.approx(0.8 * curl_var(even), rel=1e-6)
    with pytest.raises(DesignError):
        optimal_directions(1)
    for n in (2, 7, 200):  # any number of epochs, at once (200 took over 5 minutes by Nelder-Mead in n angles)
        a = np.radians(optimal_directions(n, criterion="D"))
        u = np.column_stack([np.cos(a), np.sin(a)])
        np.testing.assert_allclose(u.T @ u, n / 2 * np.eye(2), atol=1e-9)
        assert curl_var(np.radians(optimal_directions(n, criterion="curl", sigma=sigma))) == pytest.approx(
            0.8 * curl_var(np.radians(np.arange(n) * 180.0 / n)), rel=1e-6)


def test_dynamic_prediction_matches_repeated_fits():
    K, B, M = KS, np.array([[8.0, 1.0], [1.0, 6.0]]), np.array([[1.5, -0.3], [-0.3, 1.1]])
    sched = multisine(rms=0.003, f_min=0.3, f_max=10.0, period=10.0, periods=1, seed=2)
    pred = predict_dynamic(sched, K, B, M, NoiseModel(0.2, None, 0.0))
    ks = [fit_dynamic(LinearSubject(K=K, B=B, M=M, noise=Noise(0.2, 0.0)).simulate(sched, seed=s)).K for s in range(30)]
    np.testing.assert_allclose(np.std(ks, axis=0, ddof=1), pred["K_se"], rtol=0.35)


def test_design_command(tmp_path, capsys):
    spec = tmp_path / "k.json"
    spec.write_text(json.dumps({"K": KS.tolist()}))
    out, png = tmp_path / "d.json", tmp_path / "p.png"
    assert main(["design", "--stiffness", str(spec), "--curl-ratio", "0.01", "--power", "0.9", "--json", str(out),
                 "--plot", str(png), "--optimal", "8"]) == 0
    text = capsys.readouterr().out
    assert "min ratio" in text and "D-optimal directions for 8 epochs" in text
    obj = json.loads(out.read_text())
    assert len(obj["protocols"]) == 8 and all(0 <= p["power"] <= 1 for p in obj["protocols"])
    assert png.read_bytes()[:4] == b"\x89PNG"
    sched = tmp_path / "s.csv"
    assert main(["protocol", "ramp-hold", "--directions", "4", "-o", str(sched)]) == 0
    assert main(["design", "--protocol", str(sched), "--force-noise", "0.2"]) == 0
    capsys.readouterr()
    assert main(["design", "--protocol", str(sched), "--directions", "4"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["design", "--stiffness", str(tmp_path / "nope.json")]) == 2


@pytest.mark.parametrize("ratio, cv", [(0.01, 0.0), (0.005, 0.0), (0.01, 0.03)])
def test_repetitions_needed_by_bisection_equals_the_linear_search(ratio, cv):
    from ident.design import NoiseModel, predict_static, repetitions_needed
    from protocols import ramp_and_hold

    K = np.array([[300.0, -40.0], [-40.0, 200.0]])
    noise = NoiseModel(force_rms=0.3, stiffness_cv=cv)
    make = lambda r: ramp_and_hold(8, 0.008, repetitions=r, seed=0)  # noqa: E731
    linear = next((r for r in range(1, 41) if predict_static(make(r), K, noise).power(ratio) >= 0.9), None)
    assert linear is not None and linear > 1, linear  # a search with something to find
    assert repetitions_needed(make, K, noise, ratio=ratio, max_repetitions=40) == linear

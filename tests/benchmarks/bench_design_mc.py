"""Monte Carlo validation of `ident.design`: predicted curl SE and power against simulated experiments.

For each protocol, `--runs` synthetic experiments (linear subjects, the real
static estimator): the empirical SD of the curl estimate against the
predicted SE (target: within 5 %), the RMS of the estimator's reported SE
against the predicted one, and the rejection rate of the 5 % curl test at a
true curl against the predicted power (target: within 5 percentage points).
Coloured force noise (first-order low-pass) and trial-to-trial stiffness
variability (CV 0.03, 0.1) are simulated where a protocol asks for them.

    python tests/benchmarks/bench_design_mc.py [--runs 500]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # many small least-squares problems: threads only contend

import numpy as np

KS = np.array([[320.0, -45.0], [-45.0, 210.0]])


def protocols():
    from ident.design import NoiseModel
    from protocols import ramp_and_hold

    return [
        ("4 dirs x 3 reps, 8 mm, white 0.1 N", ramp_and_hold(4, 0.008, repetitions=3, seed=0), NoiseModel(0.1, None, 2e-5)),
        ("8 dirs x 2 reps, 8 mm, white 0.3 N", ramp_and_hold(8, 0.008, repetitions=2, seed=0), NoiseModel(0.3, None, 2e-5)),
        ("16 dirs x 1 rep, 4 mm, 3 Hz 0.2 N", ramp_and_hold(16, 0.004, repetitions=1, seed=0), NoiseModel(0.2, 3.0, 2e-5)),
        ("8 dirs x 2 reps, 8 mm, 0.1 N, cv 0.03", ramp_and_hold(8, 0.008, repetitions=2, seed=0),
         NoiseModel(0.1, None, 2e-5, 0.03)),
        ("8 dirs x 5 reps, 8 mm, 0.1 N, cv 0.1", ramp_and_hold(8, 0.008, repetitions=5, seed=0),
         NoiseModel(0.1, None, 2e-5, 0.1)),
    ]


def simulate(schedule, noise, K, runs, seed0=0):
    from ident import fit_static
    from synthetic import LinearSubject, Noise

    subject = LinearSubject(K=K, noise=Noise(noise.force_rms, noise.position_rms, noise.force_bandwidth,
                                             noise.stiffness_cv))
    curls, ses, rejected = [], [], []
    for r in range(runs):
        fit = fit_static(subject.simulate(schedule, seed=seed0 + r))
        curls.append(fit.curl)
        ses.append(fit.curl_se)
        rejected.append(fit.curl_test(0.05)[0] < 0.05)
    return np.array(curls), np.array(ses), np.array(rejected)


def validate(runs: int, seed0: int = 0, which=None):
    from ident.design import predict_static

    rows = []
    for k, (name, sched, noise) in enumerate(protocols()):
        if which is not None and k not in which:
            continue
        null = predict_static(sched, KS, noise)
        curls, ses, _ = simulate(sched, noise, KS, runs, seed0)
        # a curl with predicted power about 0.6
        delta = 2.3 * null.reported_se
        a = delta / 2
        K = KS + np.array([[0.0, -a], [a, 0.0]])  # curl = Kyx - Kxy = delta
        alt = predict_static(sched, K, noise)
        from ident.design import power

        pred_power = alt.power_at(delta)  # the design's: the test's exact reference under the predicted Omega
        nct_power = power(delta, alt.curl_se, alt.curl_df, reported_se=alt.reported_se, variance_df=alt.variance_df)
        _, _, rej = simulate(sched, noise, K, runs, seed0 + 100_000)
        rows.append({"protocol": name, "predicted_se": null.curl_se, "empirical_sd": float(np.std(curls, ddof=1)),
                     "predicted_reported_se": null.reported_se, "reported_se": float(np.sqrt(np.mean(ses**2))),
                     "predicted_power": pred_power, "nct_power": nct_power, "rejection_rate": float(rej.mean())})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=500)
    args = ap.parse_args()
    rows = validate(args.runs)
    print(f"{'protocol':<40} {'pred SE':>8} {'emp SD':>8} {'ratio':>6} {'pred rep SE':>11} {'rep SE':>8} {'ratio':>6} "
          f"{'pred power':>10} {'nct approx':>10} {'rejected':>9} {'diff pp':>8}")
    for r in rows:
        print(f"{r['protocol']:<40} {r['predicted_se']:8.3f} {r['empirical_sd']:8.3f} "
              f"{r['empirical_sd'] / r['predicted_se']:6.3f} {r['predicted_reported_se']:11.3f} {r['reported_se']:8.3f} "
              f"{r['reported_se'] / r['predicted_reported_se']:6.3f} {r['predicted_power']:10.3f} "
              f"{r['nct_power']:10.3f} {r['rejection_rate']:9.3f} {100 * (r['rejection_rate'] - r['predicted_power']):8.1f}")
    print(f"({args.runs} simulated experiments per protocol and hypothesis; targets: SE within 5 %, power within 5 pp)")


if __name__ == "__main__":
    main()

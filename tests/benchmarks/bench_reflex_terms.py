"""The cascade's reflex terms chosen by the data (issue 27, item 1), over seeded records of its own model
(tests/ident/cascade_cases.py: 60 s of Gaussian perturbation to 15 Hz, a 30 ms reflex, the delay estimated):

- position-only truth: the issue's subject, K_i [[400, 60], [60, 300]], K_r [[20, 60], [-20, 10]] N/m,
  no reflex viscosity, 2 mm, 0.05 N force noise;
- velocity-only truth: cascade_cases' K_i, no K_r, B_r [[3, -1.5], [-1.5, 6]] N s/m;
- both: cascade_cases' K_i, K_r (curl -80 N/m) and B_r.

For each: how often `reflex_terms='auto'` keeps exactly the true terms, K_i's and K_r's largest relative
error (median and 95th percentile over records, relative to the matrix's size ||.||_F / 2), the coverage
of the 95 % intervals of every K_i and K_r entry and their z RMS with the selection made, and the same
with the true terms given.

    python tests/benchmarks/bench_reflex_terms.py [--reps 100] [--duration 60]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests.ident, when run as a script

KI_ISSUE = np.array([[400.0, 60.0], [60.0, 300.0]])
KR_ISSUE = np.array([[20.0, 60.0], [-20.0, 10.0]])


def cases():
    from tests.ident.cascade_cases import BR, KI, KR

    zero = np.zeros((2, 2))
    return {"position": (("position",), dict(Ki=KI_ISSUE, Kr=KR_ISSUE, Br=zero, rms=0.002, force_rms=0.05)),
            "velocity": (("velocity",), dict(Ki=KI, Kr=zero, Br=BR)),
            "both": (("position", "velocity"), dict(Ki=KI, Kr=KR, Br=BR))}


def main() -> None:
    from ident import fit_cascade
    from tests.ident.cascade_cases import cascade_recording

    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=100)
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    for label, (truth_terms, options) in cases().items():
        t0 = time.perf_counter()
        right, err_i, err_r, z_auto, z_given = [], [], [], [], []
        for seed in range(args.reps):
            rec = cascade_recording(seed, duration=args.duration, **options)
            truth = {"K_i": options["Ki"], "K_r": options["Kr"]}
            for terms, zs in (("auto", z_auto), ("both" if len(truth_terms) == 2 else truth_terms[0], z_given)):
                fit = fit_cascade(rec, reflex_terms=terms)
                names = [n for n in ("K_i", "K_r") if n == "K_i" or "position" in fit.terms]
                zs.append(np.concatenate([((fit.matrix(n) - truth[n]) / fit.matrix_se(n)).ravel() for n in names]
                                         + ([] if "position" in fit.terms else [np.full(4, np.nan)])))
                if terms == "auto":
                    right.append(fit.terms == truth_terms)
                    size = lambda m: np.linalg.norm(m) / 2  # noqa: E731
                    err_i.append(np.abs(fit.matrix("K_i") - truth["K_i"]).max() / size(truth["K_i"]))
                    if "position" in truth_terms:
                        err_r.append(np.abs(fit.matrix("K_r") - truth["K_r"]).max() / size(truth["K_r"]))
                    df = fit.df
        q = stats.t.ppf(0.975, df)
        line = [f"{label}-only truth" if label != "both" else "both terms",
                f"terms right {np.mean(right):.3f} ({args.reps} records)",
                f"K_i error median {np.median(err_i):.3f} p95 {np.quantile(err_i, 0.95):.3f}"]
        if err_r:
            line.append(f"K_r error median {np.median(err_r):.3f} p95 {np.quantile(err_r, 0.95):.3f}")
        for name, z in (("selected", np.array(z_auto)), ("given", np.array(z_given))):
            zi, zr = z[:, :4], z[:, 4:]
            cov = lambda z_: np.nanmean(np.abs(z_) <= q)  # noqa: E731
            rms = lambda z_: np.sqrt(np.nanmean(z_**2))  # noqa: E731
            part = f"{name}: K_i coverage {cov(zi):.3f} z RMS {rms(zi):.2f}"
            if "position" in truth_terms:
                part += f", K_r coverage {cov(zr):.3f} z RMS {rms(zr):.2f}"
            line.append(part)
        print("; ".join(line) + f"; {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()

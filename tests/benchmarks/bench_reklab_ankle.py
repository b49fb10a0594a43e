"""REKLAB's real human ankle records (reklab/reklab_public, stiffnessID/experimental_data.mat: five 60 s
records at 1 kHz, PRBS position perturbations, channels pos1 (rad) and tq1 (N m); GPL v2, so not shipped).

For each record: the mean torque and angle, the intrinsic-only dynamic fit's K, the parallel-cascade fit
(rectified velocity reflex through a low-pass) with its intrinsic K, inertia, reflex delay, gain and corner,
the total and intrinsic-only VAF, and the fit's time; the frf and irf fits' K against the dynamic fit's
(each +/- its SE); then the dynamic fit with --force-sign -1, which must
give a negative inertia and the warning.

    SPRINGLIKE_REKLAB=/path/to/folder python tests/benchmarks/bench_reklab_ankle.py
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

RECORDS = ("z_df", "z_pf", "z_df2", "z_df3", "z_pf2")


def main() -> None:
    from ident import fit_cascade, fit_dynamic, fit_frf, fit_irf
    from protocols import read_recording

    path = Path(os.environ.get("SPRINGLIKE_REKLAB", "/work/realdata/reklab")) / "experimental_data.mat"
    if not path.is_file():
        sys.exit(f"{path} is absent: set SPRINGLIKE_REKLAB to the folder holding REKLAB's experimental_data.mat")
    print(f"{'record':<7} {'T0 N m':>7} {'angle':>6} {'K dyn':>7} {'K_i':>13} {'I':>7} {'delay ms':>8} "
          f"{'gain':>6} {'corner':>6} {'VAF tot':>7} {'VAF int':>7} {'s':>5}   {'K dyn':>11} {'K frf':>11} {'K irf':>11}")
    for name in RECORDS:
        rec = read_recording(path, columns={"x": f"{name}:pos1", "fx": f"{name}:tq1"},
                             units={"position": "rad", "force": "N*m"})
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            dyn = fit_dynamic(rec)
            frf, irf = fit_frf(rec), fit_irf(rec)
            t0 = time.perf_counter()
            cas = fit_cascade(rec, nonlinearity="rectify")
            dt = time.perf_counter() - t0
        said = {str(w.message) for w in caught}
        flags = ",".join(tag for tag, text in (("delay-undetermined", "delay is not determined"),
                                                ("split", "poorly separated"), ("sign", "--force-sign"))
                         if any(text in m for m in said)) or "-"
        K_i, K_i_se = cas.matrix("K_i")[0, 0], cas.matrix_se("K_i")[0, 0]
        out = cas.to_dict()
        gain = out["reflex"]["B"][0][0]
        corner = (cas.reflex_lowpass or {}).get("corner_hz", float("nan"))
        print(f"{name:<7} {rec.force.mean():>7.2f} {rec.position.mean():>6.3f} {dyn.K[0, 0]:>7.1f} "
              f"{K_i:>7.1f}+/-{K_i_se:<4.1f} {cas.matrix('M')[0, 0]:>7.4f} {1000 * cas.delay:>8.0f} "
              f"{gain:>6.1f} {corner:>6.2f} "
              f"{cas.vaf['total']:>7.1f} {cas.vaf['intrinsic_only']:>7.1f} {dt:>5.1f}   "
              + "  ".join(f"{f.K[0, 0]:>6.1f}+/-{f.K_se[0, 0]:<3.1f}" for f in (dyn, frf, irf)) + f"  {flags}", flush=True)
    rec = read_recording(path, columns={"x": "z_pf:pos1", "fx": "z_pf:tq1"},
                         units={"position": "rad", "force": "N*m"}, force_sign=-1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dyn = fit_dynamic(rec)
    named = any("--force-sign" in str(w.message) for w in caught)
    print(f"\n--force-sign -1 on z_pf: K {dyn.K[0, 0]:.1f}, I {dyn.M[0, 0]:.4f} kg m^2 "
          f"({dyn.M[0, 0] / dyn.M_se[0, 0]:.0f} SE); warning given: {named}")


if __name__ == "__main__":
    main()

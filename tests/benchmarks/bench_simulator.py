"""The vectorised simulator against one scipy ``solve_ivp`` run per subject.

A population of 200 arm subjects (DESIGN.md's arm, 30 % lognormal spread of
muscle stiffness, 5 deg of posture) through the standard protocol (40
ramp-and-hold epochs, 48.5 s): springlike's batch simulator (RK4 at 0.5 ms,
every subject at once) against ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6,
max_step 0.5 ms so that it resolves the same command) on the same model, one
subject at a time. solve_ivp is timed on `--ivp-subjects` subjects (default 3)
and its per-subject time multiplied by 200; the printout says so.

    python tests/benchmarks/bench_simulator.py [--n 200] [--ivp-subjects 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_ivp


def ivp_one(subject, schedule) -> float:
    """Integrate one subject with solve_ivp; returns seconds taken."""
    from synthetic import BatchChain

    chain = BatchChain.stack([subject.chain])
    R, Rv = subject.muscles.joint_stiffness(), subject.muscles.joint_viscosity()
    kr, br = subject.robot.stiffness, subject.robot.damping
    x0 = subject.hand
    v_cmd = schedule.derivatives()[0]
    n = subject.chain.n_links

    def rhs(t, y):
        q, qd = y[None, :n], y[None, n:]
        m, c, jac, x, v = chain.dynamics(q, qd)
        d = np.array([np.interp(t, schedule.t, schedule.displacement[:, k]) for k in range(2)])
        vd = np.array([np.interp(t, schedule.t, v_cmd[:, k]) for k in range(2)])
        force = kr * (x0 + d - x[0]) + br * (vd - v[0])
        tau = -R @ (q[0] - subject.q0) - Rv @ qd[0] + jac[0].T @ force - c[0]
        return np.concatenate([qd[0], np.linalg.solve(m[0], tau)])

    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (schedule.t[0], schedule.t[-1]), np.concatenate([subject.q0, np.zeros(n)]),
                    t_eval=schedule.t, rtol=1e-6, atol=1e-9, max_step=5e-4)
    assert sol.success, sol.message
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--ivp-subjects", type=int, default=3)
    args = ap.parse_args()
    from protocols import ramp_and_hold
    from synthetic import draw_population, simulate

    subjects = draw_population({"cv": {"muscle_stiffness": 0.3}, "posture_sd_deg": [5.0, 5.0]}, args.n, seed=0)
    schedule = ramp_and_hold(seed=0)
    t0 = time.perf_counter()
    recs = simulate(subjects, schedule, seeds=range(args.n))
    ours = time.perf_counter() - t0
    assert len(recs) == args.n
    per = [ivp_one(s, schedule) for s in subjects[: args.ivp_subjects]]
    theirs = float(np.mean(per)) * args.n
    print(f"population of {args.n} subjects, standard protocol ({schedule.duration:.1f} s simulated each)")
    print(f"springlike simulate (batch, RK4 0.5 ms): {ours:10.1f} s")
    print(f"solve_ivp per subject (RK45):           {np.mean(per):10.1f} s each, measured on {len(per)}; "
          f"x {args.n} = {theirs:.0f} s")
    print(f"ratio: {theirs / ours:.1f}x")


if __name__ == "__main__":
    main()

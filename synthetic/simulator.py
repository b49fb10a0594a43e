"""The simulator: a schedule run on arm subjects, vectorised over a batch axis.

The skeleton is an admittance and the muscles, reflexes and robot impedances
(Appendix III): each step integrates M(q) qddot + c(q, qdot) = tau with

    tau = -R (q - q_eq) - R_v (qdot - qdot_eq)                 muscles
          - G_p dq(t - d) - G_v dqdot(t - d)                   reflexes (dq = q - q_eq)
          + J^T [K_r (x_cmd - x) + B_r (v_cmd - v) + F_tremor] robot servo, tremor

by classical Runge-Kutta (fixed step, default 0.5 ms, so two steps per 1 kHz
log sample). The command is the virtual trajectory x_eq (the posture, or a
minimum-jerk movement) plus the schedule's displacement, which between schedule
samples is the quintic Hermite interpolant of its displacement, velocity and
acceleration. Reflex torques come from a ring buffer of past states: at each
Runge-Kutta stage the state exactly the delay earlier (the midpoint stage takes
the mean of the two stored states around it). The logged force is the force the hand exerts
on the handle, -(K_r (x_cmd - x) + B_r (v_cmd - v)), plus white sensor noise and
drift; the logged position is the hand's plus encoder noise.

Every array has a leading batch axis (trials and subjects), so a population
costs about what one subject costs; a small batch of two-link arms, whose step
is a few hundred float operations, runs subject by subject in Python floats
instead (`synthetic.two_link`, the same loop, 20x faster for one subject).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from protocols.budget import check_simulation
from protocols.errors import SubjectError
from protocols.recording import Recording
from protocols.schedule import Schedule, min_jerk

from .arm import ArmSubject
from .batch import BatchChain
from .joint_space import joint_to_endpoint_stiffness
from .two_link import integrate_two_link

__all__ = ["simulate", "rk4_step", "DEFAULT_DT"]

DEFAULT_DT = 0.0005
#: Two-link batches of up to this many subjects run subject by subject in `synthetic.two_link`; larger ones, and
#: n links, in the vectorised loop (2900 samples: 1 subject 0.15 s against 3.4 s; 8 1.4 against 4.5; 32 5.7
#: against 5.0). The test of the two loops' equality sets it to 0.
SCALAR_MAX_SUBJECTS = 16


def rk4_step(f, q: NDArray, qd: NDArray, h: float, args0, args_mid, args1) -> tuple[NDArray, NDArray]:
    """One classical Runge-Kutta step of q' = qd, qd' = f(q, qd, *args); args at t, t + h/2, t + h."""
    a1 = f(q, qd, *args0)
    q2, v2 = q + 0.5 * h * qd, qd + 0.5 * h * a1
    a2 = f(q2, v2, *args_mid)
    q3, v3 = q + 0.5 * h * v2, qd + 0.5 * h * a2
    a3 = f(q3, v3, *args_mid)
    q4, v4 = q + h * v3, qd + h * a3
    a4 = f(q4, v4, *args1)
    return (q + h / 6.0 * (qd + 2 * v2 + 2 * v3 + v4), qd + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4))


def _ik2(lengths: NDArray, x: NDArray) -> NDArray:
    """Two-link inverse kinematics (elbow q2 >= 0), batched: x (B, 2) -> q (B, 2)."""
    l1, l2 = lengths[:, 0], lengths[:, 1]
    c2 = np.clip((x[:, 0] ** 2 + x[:, 1] ** 2 - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0)
    q2 = np.arccos(c2)
    q1 = np.arctan2(x[:, 1], x[:, 0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    return np.stack([q1, q2], axis=1)


class _Virtual:
    """The equilibrium trajectory of each subject: (x_eq, xd_eq, q_eq, qd_eq) at time t."""

    def __init__(self, subjects: Sequence[ArmSubject], chain: BatchChain):
        self.chain = chain
        self.q0 = np.stack([s.q0 for s in subjects])
        self.x0 = chain.endpoint(self.q0)
        moving = [s.movement for s in subjects]
        self.moves = any(m is not None for m in moving)
        if self.moves:
            self.target = np.stack([np.asarray(m.target) if m else x for m, x in zip(moving, self.x0)])
            self.start = np.array([m.start if m else 0.0 for m in moving])
            self.duration = np.array([m.duration if m else 1.0 for m in moving])
            for m, s in zip(moving, subjects):
                if m is not None:
                    reach = s.chain.lengths.sum()
                    if np.hypot(*m.target) >= reach or np.hypot(*m.target) <= abs(s.chain.lengths[0] - s.chain.lengths[1]):
                        raise SubjectError(f"subject {s.name}: movement target {list(m.target)} m is out of reach")

    def at(self, t: float):
        if not self.moves:
            zeros = np.zeros_like(self.x0)
            return self.x0, zeros, self.q0, np.zeros_like(self.q0)
        tau = (t - self.start) / self.duration
        s, sd = min_jerk(tau), min_jerk(tau, 1) / self.duration
        span = self.target - self.x0
        x = self.x0 + s[:, None] * span
        xd = sd[:, None] * span
        q = _ik2(self.chain.lengths, x)
        qd = np.linalg.solve(self.chain.jacobian(q), xd[:, :, None])[:, :, 0]
        return x, xd, q, qd


def _lognormal(rng: np.random.Generator, cv: float, size: int) -> NDArray:
    if cv == 0:
        return np.ones(size)
    sigma = np.sqrt(np.log1p(cv * cv))
    return np.exp(sigma * rng.standard_normal(size) - 0.5 * sigma * sigma)


def simulate(subjects: Sequence[ArmSubject], schedule: Schedule, *, seeds: Sequence[int | None] | None = None,
             dt: float = DEFAULT_DT, progress: Any = None) -> list[Recording]:
    """Run `schedule` on each subject of a batch and return one Recording per subject.

    Parameters
    ----------
    subjects : sequence of ArmSubject
        The batch (trials of one subject, or a population); all chains need the same number of links.
    schedule : Schedule
        The commanded displacement, relative to each subject's virtual trajectory.
    seeds : sequence of int, optional
        One seed per subject for its noise and variability (default 0, 1, 2, ...).
    dt : float
        Integration step, s (default 0.5 ms); rounded so that a whole number of steps fits a log sample.
    progress : callable, optional
        Called with the fraction done, now and then (for a progress bar).
    """
    subjects = list(subjects)
    if not subjects:
        raise SubjectError("simulate needs at least one subject")
    if not all(isinstance(s, ArmSubject) for s in subjects):
        raise SubjectError("simulate takes ArmSubject objects (a LinearSubject has its own simulate)")
    n = subjects[0].chain.n_links
    if any(s.chain.n_links != n for s in subjects):
        raise SubjectError("all subjects of a batch need chains with the same number of links")
    seeds = list(range(len(subjects))) if seeds is None else list(seeds)
    if len(seeds) != len(subjects):
        raise SubjectError(f"give one seed per subject: {len(subjects)} subjects, {len(seeds)} seeds")
    if not dt > 0:
        raise SubjectError(f"invalid value for the 'dt' parameter: expected > 0 s, but got {dt!r}")
    check_simulation(len(schedule.t), len(subjects), "simulate fewer subjects at once or use a shorter protocol")
    sub = max(1, int(round(1.0 / (schedule.rate * dt))))
    h = 1.0 / (schedule.rate * sub)
    b = len(subjects)
    rngs = [np.random.default_rng(s) for s in seeds]
    chain = BatchChain.stack([s.chain for s in subjects])
    virtual = _Virtual(subjects, chain)

    # trial-to-trial variability of the muscle stiffness (per muscle group, lognormal)
    factors = [_lognormal(r, s.noise.stiffness_cv, s.muscles.stiffness.size) for r, s in zip(rngs, subjects)]
    trial_muscles = [replace(s.muscles, stiffness=s.muscles.stiffness * f, viscosity=s.muscles.viscosity * f)
                     for s, f in zip(subjects, factors)]
    R = np.stack([m.joint_stiffness() for m in trial_muscles])
    Rv = np.stack([m.joint_viscosity() for m in trial_muscles])
    Gp = np.stack([s.reflex.position_gain for s in subjects])
    Gv = np.stack([s.reflex.velocity_gain for s in subjects])
    Kr = np.array([s.robot.stiffness for s in subjects])[:, None]
    Br = np.array([s.robot.damping for s in subjects])[:, None]
    delay = np.array([int(round(s.reflex.delay / h)) for s in subjects])
    rectify = np.array([s.reflex.rectify == "velocity" for s in subjects])[:, None]
    ring = int(delay.max()) + 1
    has_reflex = bool(np.any(Gp) or np.any(Gv))
    tremor_amp = np.array([s.noise.tremor_amplitude for s in subjects])[:, None]
    tremor_w = 2 * np.pi * np.array([s.noise.tremor_frequency for s in subjects])[:, None]
    tremor_phase = np.stack([r.uniform(0, 2 * np.pi, 2) for r in rngs])

    # the command on the half-step grid
    n_log = schedule.t.size
    steps = (n_log - 1) * sub
    grid = schedule.t[0] + np.arange(2 * steps + 1) * (h / 2)
    d_half, v_half = _command_on_grid(schedule, grid)

    if n == 2 and b <= SCALAR_MAX_SUBJECTS:  # one subject at a time in Python floats (synthetic/two_link.py): faster
        out = tuple(np.empty((n_log, b, 2)) for _ in range(4))
        _two_links(subjects, chain, virtual, grid, d_half, v_half, sub, steps, h,
                   dict(Kr=Kr, Br=Br, R=R, Rv=Rv, Gp=Gp, Gv=Gv, delay=delay, rectify=rectify, amp=tremor_amp,
                        w=tremor_w, phase=tremor_phase), out, progress)
        return _recordings(subjects, seeds, rngs, schedule, out[2], out[1], out[0], out[3], factors, R, virtual, n_log)

    def accel(q, qd, x_cmd, v_cmd, q_eq, qd_eq, t_reflex, t_tremor):
        m, c, jac, x, v = chain.dynamics(q, qd)
        force = Kr * (x_cmd - x) + Br * (v_cmd - v) + t_tremor
        rhs = (t_reflex - c - (R @ (q - q_eq)[:, :, None])[:, :, 0] - (Rv @ (qd - qd_eq)[:, :, None])[:, :, 0]
               + (force[:, None, :] @ jac)[:, 0])
        if n == 2:  # closed-form 2x2 solve: the generic one costs more than the rest of the step
            det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
            out = np.empty_like(rhs)
            out[:, 0] = (m[:, 1, 1] * rhs[:, 0] - m[:, 0, 1] * rhs[:, 1]) / det
            out[:, 1] = (m[:, 0, 0] * rhs[:, 1] - m[:, 1, 0] * rhs[:, 0]) / det
            return out
        return np.linalg.solve(m, rhs[:, :, None])[:, :, 0]

    def stage(i):
        t = grid[i]
        x_eq, xd_eq, q_eq, qd_eq = virtual.at(t)
        trem = tremor_amp * np.sin(tremor_w * t + tremor_phase) if tremor_amp.any() else 0.0
        return x_eq + d_half[i], xd_eq + v_half[i], q_eq, qd_eq, trem

    q = virtual.q0.copy()
    qd = np.zeros_like(q)
    hist_dq = np.zeros((ring, b, n))
    hist_dqd = np.zeros((ring, b, n))
    rows = np.arange(b)
    out_q = np.empty((n_log, b, n))
    out_x = np.empty((n_log, b, 2))
    out_f = np.empty((n_log, b, 2))
    out_cmd = np.empty((n_log, b, 2))
    zero_reflex = np.zeros((b, n))

    def log(k, q, qd, s):
        x_cmd, v_cmd = s[0], s[1]
        _, _, _, x, v = chain.dynamics(q, qd)
        out_q[k], out_x[k], out_cmd[k] = q, x, x_cmd
        out_f[k] = -(Kr * (x_cmd - x) + Br * (v_cmd - v))

    s0 = stage(0)
    log(0, q, qd, s0)
    report = max(1, steps // 100)
    with np.errstate(over="ignore", invalid="ignore"):  # divergence is checked below, once per log sample
        for k in range(steps):
            s_mid, s1 = stage(2 * k + 1), stage(2 * k + 2)
            t0_r = t_mid_r = t1_r = zero_reflex
            if has_reflex:
                # the state exactly `delay` steps before each RK4 stage: stored states at the stage ends,
                # their mean at the midpoint (a torque held over the step delayed the reflex by h/2 more)
                slot = k % ring
                hist_dq[slot], hist_dqd[slot] = q - s0[2], qd - s0[3]
                lag0 = k - delay
                lag1 = np.where(delay > 0, lag0 + 1, lag0)  # no delay: the step's start, held
                d0 = [np.where((lag0 >= 0)[:, None], hist[lag0 % ring, rows], 0.0) for hist in (hist_dq, hist_dqd)]
                d1 = [np.where((lag1 >= 0)[:, None], hist[lag1 % ring, rows], 0.0) for hist in (hist_dq, hist_dqd)]

                def reflex_torque(dq_del, dqd_del):
                    dqd_del = np.where(rectify, np.maximum(dqd_del, 0.0), dqd_del)
                    return -(Gp @ dq_del[:, :, None])[:, :, 0] - (Gv @ dqd_del[:, :, None])[:, :, 0]

                t0_r, t1_r = reflex_torque(*d0), reflex_torque(*d1)
                t_mid_r = reflex_torque(0.5 * (d0[0] + d1[0]), 0.5 * (d0[1] + d1[1]))
            q, qd = rk4_step(accel, q, qd, h, (*s0[:4], t0_r, s0[4]), (*s_mid[:4], t_mid_r, s_mid[4]),
                             (*s1[:4], t1_r, s1[4]))
            s0 = s1
            if (k + 1) % sub == 0:
                if not np.all(np.isfinite(qd)):
                    raise _diverged()
                log((k + 1) // sub, q, qd, s1)
            if progress is not None and k % report == 0:
                progress(k / steps)
    if progress is not None:
        progress(1.0)
    return _recordings(subjects, seeds, rngs, schedule, out_f, out_x, out_q, out_cmd, factors, R, virtual, n_log)


def _two_links(subjects, chain, virtual, grid, d_half, v_half, sub, steps, h, batch, out, progress) -> None:
    """`simulate`'s loop for a batch of two-link arms, one subject at a time (`integrate_two_link`)."""
    equilibrium = None
    if virtual.moves:  # (grid, b, 2) each, as the vectorised loop evaluates it at every stage
        points = [virtual.at(float(t)) for t in grid]
        equilibrium = [np.stack([pt[j] for pt in points]) for j in range(4)]
    command = (d_half[:, 0].tolist(), d_half[:, 1].tolist(), v_half[:, 0].tolist(), v_half[:, 1].tolist())
    b = len(subjects)
    for i in range(b):
        consts = {"l1": float(chain.lengths[i, 0]), "l2": float(chain.lengths[i, 1]), "a2": float(chain._a2[i]),
                  "m90": chain._m_at_right_angle[i].tolist(), "Kr": float(batch["Kr"][i, 0]),
                  "Br": float(batch["Br"][i, 0]), "delay": int(batch["delay"][i]),
                  "rectify": bool(batch["rectify"][i, 0]), "q0": virtual.q0[i].tolist(), "x0": virtual.x0[i].tolist(),
                  "t0": float(grid[0]),
                  "tremor": (float(batch["amp"][i, 0]), float(batch["w"][i, 0]), *batch["phase"][i].tolist())}
        consts.update({k: batch[k][i].tolist() for k in ("R", "Rv", "Gp", "Gv")})
        eq = None if equilibrium is None else [a[:, i] for a in equilibrium]
        report = None if progress is None else (lambda f, i=i: progress((i + f) / b))
        if not integrate_two_link(consts, command, eq, sub, steps, h, tuple(o[:, i] for o in out), report):
            raise _diverged()
    if progress is not None:
        progress(1.0)


def _command_on_grid(schedule: Schedule, grid: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The commanded displacement and its velocity between schedule samples: the quintic Hermite
    interpolant through each sample's displacement, velocity and acceleration, so the command is twice
    continuously differentiable.

    Linear interpolation made the command's velocity jump at every schedule sample; behind the massless
    servo the hand's jerk then jumped too, and its acceleration estimated from 1 kHz samples missed 0.1 % of
    the inertial force in band (0.0024 of 2.4 N at 0.3 mm, 15 Hz; 16 times less at a 4 kHz schedule; 3e-6 N
    with this interpolant): enough to bias the intrinsic/reflex split, which amplifies any misfit of the
    second-order model. (scipy's ``BPoly.from_derivatives`` builds the same interpolant but took 9 s for a
    60 s schedule; the basis below is evaluated in one vectorised pass.)
    """
    v, a = schedule.derivatives()
    t, x = schedule.t, schedule.displacement
    g = np.clip(grid, t[0], t[-1])
    i = np.clip(np.searchsorted(t, g, side="right") - 1, 0, t.size - 2)
    h = (t[i + 1] - t[i])[:, None]
    s = ((g - t[i]) / h[:, 0])[:, None]
    s2, s3 = s * s, s * s * s
    s4, s5 = s3 * s, s3 * s2
    basis = (1 - 10 * s3 + 15 * s4 - 6 * s5, s - 6 * s3 + 8 * s4 - 3 * s5, 0.5 * (s2 - 3 * s3 + 3 * s4 - s5),
             10 * s3 - 15 * s4 + 6 * s5, -4 * s3 + 7 * s4 - 3 * s5, 0.5 * (s3 - 2 * s4 + s5))
    slope = (-30 * s2 + 60 * s3 - 30 * s4, 1 - 18 * s2 + 32 * s3 - 15 * s4, 0.5 * (2 * s - 9 * s2 + 12 * s3 - 5 * s4),
             30 * s2 - 60 * s3 + 30 * s4, -12 * s2 + 28 * s3 - 15 * s4, 0.5 * (3 * s2 - 8 * s3 + 5 * s4))
    nodes = (x[i], h * v[i], h * h * a[i], x[i + 1], h * v[i + 1], h * h * a[i + 1])
    d_out = sum(b_ * n_ for b_, n_ in zip(basis, nodes))
    v_out = sum(b_ * n_ for b_, n_ in zip(slope, nodes)) / h
    return d_out, v_out


def _diverged() -> SubjectError:
    return SubjectError("the simulation diverged (non-finite state); check the subject's stiffness, robot, "
                        "reflex gains and delay (delayed feedback can make an arm unstable)")


def _recordings(subjects, seeds, rngs, schedule, out_f, out_x, out_q, out_cmd, factors, R, virtual, n_log):
    if not np.all(np.isfinite(out_f)):
        raise _diverged()
    recordings = []
    for i, (s, seed, rng) in enumerate(zip(subjects, seeds, rngs)):
        force = out_f[:, i] + rng.normal(0.0, s.noise.force_rms, (n_log, 2))
        if s.noise.drift_rms > 0:
            white = rng.standard_normal((n_log, 2))
            sos = signal.butter(2, s.noise.drift_bandwidth, fs=schedule.rate, output="sos")
            drift = signal.sosfiltfilt(sos, white, axis=0)
            force = force + s.noise.drift_rms * drift / drift.std(axis=0)
        position = out_x[:, i] + rng.normal(0.0, s.noise.position_rms, (n_log, 2))
        recordings.append(Recording(t=schedule.t, position=position, force=force, commanded=out_cmd[:, i],
                                    joint_angles=out_q[:, i], epoch=schedule.epoch, phase=schedule.phase,
                                    metadata=_metadata(s, seed, schedule, factors[i], R[i], virtual, i)))
    return recordings


def _metadata(s: ArmSubject, seed, schedule: Schedule, factors, R_trial, virtual: _Virtual, i: int) -> dict:
    truth = s.truth()
    r_total = R_trial + s.reflex.position_gain
    truth["K"] = joint_to_endpoint_stiffness(r_total, s.q0, s.chain).tolist()
    truth["R"] = r_total.tolist()
    truth["K_intrinsic"] = joint_to_endpoint_stiffness(R_trial, s.q0, s.chain).tolist()
    truth["stiffness_factors"] = np.asarray(factors).tolist()
    if s.movement is not None:
        times = schedule.t[::10]
        kt = []
        for t in times:
            q_eq = virtual.at(float(t))[2][i]
            kt.append([float(t), *joint_to_endpoint_stiffness(r_total, q_eq, s.chain).ravel().tolist()])
        truth["K_t"] = kt  # rows: t, Kxx, Kxy, Kyx, Kyy along the virtual trajectory, every 10 samples
    hand = s.hand
    return {
        "subject": s.name, "subject_model": s.to_dict(),
        "posture": {"q_deg": np.degrees(s.q0).tolist(), "x": float(hand[0]), "y": float(hand[1])},
        "link_lengths_m": s.chain.lengths.tolist(), "sampling_rate_hz": schedule.rate,
        "units": {"t": "s", "position": "m", "force": "N", "joint_angles": "rad"}, "force_sign": 1.0,
        "protocol": schedule.options, "seed": seed, "synthetic": True, "truth": truth,
    }


ArmSubject.register_simulator(simulate)

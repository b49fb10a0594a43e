"""A linear hand (K, B, M, its own force noise n) behind a compliant position servo (Ks, Bs), for the
closed-loop tests of the frequency response. The handle is massless:

    M a = -K x - B v + n - F_h,      F_h = Ks (x - x_cmd) + Bs (v - v_cmd),

F_h the force the hand exerts on the handle (what the sensor reads). The force noise moves the handle
through the servo's compliance, so it is correlated with the position; the command is not.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg, signal

from protocols import Recording, stochastic

K = np.array([[300.0, -40.0], [-20.0, 210.0]])
B = np.array([[8.0, 1.0], [1.0, 6.0]])
M = np.array([[1.5, -0.3], [-0.3, 1.1]])


def recording(seed: int, *, servo_k: float = 3000.0, servo_b: float = 30.0, noise_n: float = 2.0,
              duration: float = 60.0) -> Recording:
    sched = stochastic(rms=0.002, bandwidth=10.0, duration=duration, seed=seed)
    t, xc = sched.t, sched.displacement
    vc, _ = sched.derivatives()
    rng = np.random.default_rng(50_000 + seed)
    sos = signal.butter(2, 5.0, fs=sched.rate, output="sos")
    n = signal.sosfilt(sos, rng.standard_normal((t.size, 2)), axis=0)
    n *= noise_n / n.std(axis=0)
    Ks, Bs = servo_k * np.eye(2), servo_b * np.eye(2)
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ (K + Ks), -Mi @ (B + Bs)]])
    Bu = np.block([[np.zeros((2, 6))], [Mi @ Ks, Mi @ Bs, Mi]])
    y = lsim_modal(A, Bu, np.hstack([xc, vc, n]), float(t[1] - t[0]))
    x, v = y[:, :2], y[:, 2:]
    force = (x - xc) @ Ks.T + (v - vc) @ Bs.T + 0.05 * rng.standard_normal((t.size, 2))
    position = x + rng.normal(0.0, 20e-6, x.shape)
    return Recording(t=t, position=position, force=force, commanded=xc, metadata={"source": f"closed-loop {seed}"})


def lsim_modal(A: np.ndarray, Bu: np.ndarray, U: np.ndarray, dt: float) -> np.ndarray:
    """The states of x' = A x + Bu u from x(0) = 0, u linear between samples: scipy.signal.lsim's
    discretisation (the matrix exponential of the augmented system), its recurrence solved in the modal
    coordinates of the discrete A by one first-order filter per mode instead of lsim's Python loop over
    samples (5.4 s for 300 s at 1 kHz; equal to lsim to 1e-9 of the states' scale, tested)."""
    n, m = A.shape[0], Bu.shape[1]
    aug = np.zeros((n + 2 * m, n + 2 * m))
    aug[:n, :n], aug[:n, n : n + m], aug[n : n + m, n + m :] = A * dt, Bu * dt, np.eye(m)
    e = linalg.expm(aug)
    Ad, Bd1 = e[:n, :n], e[:n, n + m :]
    Bd0 = e[:n, n : n + m] - Bd1
    w = np.zeros((U.shape[0], n))
    w[1:] = U[:-1] @ Bd0.T + U[1:] @ Bd1.T
    lam, V = np.linalg.eig(Ad)
    modes = np.linalg.inv(V) @ w.T  # (n, samples); a solve with 300k right-hand sides cost 10 times more
    for i in range(n):
        modes[i] = signal.lfilter([1.0], [1.0, -lam[i]], modes[i])
    return (V @ modes).real.T

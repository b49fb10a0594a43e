"""Recordings of the cascade's own model, built here (not by springlike's simulator): a stochastic
displacement, an intrinsic K, B, M and a delayed reflex K_r, B_r (optionally on the half-wave-rectified
velocity), force noise and encoder noise."""

import numpy as np

from protocols import Recording, stochastic

KI = np.array([[300.0, -40.0], [-40.0, 450.0]])  # symmetric: Hogan's spring-like intrinsic stiffness
BI = np.array([[10.0, -3.0], [-3.0, 37.0]])
M = np.array([[1.5, 0.2], [0.2, 1.0]])
KR = np.array([[120.0, 90.0], [10.0, 160.0]])  # unequal heteronymous gains: curl -80 N/m
BR = np.array([[3.0, -1.5], [-1.5, 6.0]])


def delayed(z: np.ndarray, lag: int) -> np.ndarray:
    return np.vstack([np.zeros((lag, z.shape[1])), z[:-lag]])


LINKS = (0.33, 0.34)
HAND = np.array([0.0, 0.45])


def ik(p: np.ndarray) -> np.ndarray:
    """Joint angles (shoulder, elbow flexed) of a two-link arm with `LINKS` at hand positions p (n, 2)."""
    l1, l2 = LINKS
    c2 = (np.sum(p**2, axis=1) - l1**2 - l2**2) / (2 * l1 * l2)
    q2 = np.arccos(np.clip(c2, -1, 1))
    q1 = np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    return np.column_stack([q1, q2])


def jacobian(q: np.ndarray) -> np.ndarray:
    l1, l2 = LINKS
    s1, c1, s12, c12 = np.sin(q[..., 0]), np.cos(q[..., 0]), np.sin(q[..., 0] + q[..., 1]), np.cos(q[..., 0] + q[..., 1])
    return np.stack([np.stack([-l1 * s1 - l2 * s12, -l2 * s12], -1), np.stack([l1 * c1 + l2 * c12, l2 * c12], -1)], -2)


def cascade_recording(seed: int, *, duration: float = 30.0, delay: float = 0.030, Kr=KR, Br=BR, Ki=KI,
                      force_rms: float = 0.2, position_rms: float = 20e-6, rms: float = 0.003, bandwidth: float = 15.0,
                      rectify: bool = False, noise_bandwidth: float | None = None, parts: bool = False):
    """`noise_bandwidth` (Hz) low-passes the force noise (default white). With `rectify`, the reflex's velocity pathway is C max(qdot(t - tau), 0) on the joint velocities of a
    two-link arm at the hand, C = -Br J (so that Br is its endpoint gain for stretching velocities).
    With `parts`, also returns the noise-free intrinsic and reflex forces (each (n, 2), N)."""
    s = stochastic(rms, bandwidth, duration, kind="gaussian", seed=seed)
    d = s.displacement
    v, a = s.derivatives()[:2]
    lag = int(round(delay * s.rate))
    q = ik(HAND + d)
    if rectify:
        qd = np.linalg.solve(jacobian(q), v[:, :, None])[:, :, 0]
        C = -np.asarray(Br) @ jacobian(ik(HAND[None])[0])
        vel = -delayed(np.maximum(qd, 0.0), lag) @ C.T  # the force is minus the pathway's output
    else:
        vel = delayed(v, lag) @ np.asarray(Br).T
    rng = np.random.default_rng(1000 + seed)
    f_intrinsic = -(d @ np.asarray(Ki).T + v @ BI.T + a @ M.T)
    f_reflex = -(delayed(d, lag) @ np.asarray(Kr).T + vel)
    f = f_intrinsic + f_reflex
    noise = rng.normal(0.0, 1.0, d.shape)
    if noise_bandwidth is not None:  # coloured force noise: low-passed, rescaled to force_rms
        from scipy import signal

        noise = signal.sosfiltfilt(signal.butter(2, noise_bandwidth, fs=s.rate, output="sos"), noise, axis=0)
        noise /= noise.std(axis=0)
    f = f + force_rms * noise
    meta = {"truth": {"K_intrinsic": np.asarray(Ki).tolist(), "K_reflex": np.asarray(Kr).tolist(), "reflex_delay_s": delay},
            "link_lengths_m": list(LINKS)}
    rec = Recording(t=s.t, position=HAND + d + rng.normal(0.0, position_rms, d.shape), force=f,
                    commanded=HAND + d, joint_angles=q, phase=s.phase, metadata=meta)
    return (rec, f_intrinsic, f_reflex) if parts else rec

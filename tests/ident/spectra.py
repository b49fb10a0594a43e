"""An independent generator for the IRF's calibration over perturbation spectra (issue 30, item 2).

It shares nothing with `synthetic/` but the Recording container: the displacement is drawn here, in the
frequency domain, with its exact derivatives, and the force is F = -(K d + B v + M a) + white noise. The
encoder noise is added to the measured position; the command is the displacement itself. Three spectra:

- ``stochastic``: the package's own `protocols.stochastic` (10 Hz), its displacement and exact derivatives;
- ``butterworth``: Gaussian, a 4th-order Butterworth magnitude at 10 Hz (a slow roll-off: the acceleration's
  power is flat above 10 Hz, to the recording's band edge);
- ``multisine``: random-phase lines every 0.05 Hz from 0.3 to 12 Hz, equal amplitudes.
"""

from __future__ import annotations

import numpy as np

from protocols import Recording, stochastic

K = np.array([[320.0, -40.0], [-20.0, 210.0]])
B = np.array([[8.0, 1.0], [1.0, 6.0]])
M = np.array([[1.5, -0.3], [-0.3, 1.1]])
SPECTRA = ("stochastic", "butterworth", "multisine")
RATE = 1000.0
NOISE_STREAM = 20261218


def _shaped(kind: str, m: int, rng: np.random.Generator):
    f = np.fft.rfftfreq(m, 1.0 / RATE)
    if kind == "butterworth":
        coef = (rng.standard_normal((f.size, 2)) + 1j * rng.standard_normal((f.size, 2)))
        coef *= (1.0 / np.sqrt(1.0 + (f / 10.0) ** 8))[:, None]
    else:  # multisine: lines on a 0.05 Hz grid, random phases
        grid = np.round(f / 0.05, 6)
        lines = (f >= 0.3) & (f <= 12.0) & (grid == np.round(grid))
        coef = lines[:, None] * np.exp(2j * np.pi * rng.random((f.size, 2)))
    coef[0] = 0.0
    w = 2j * np.pi * f[:, None]
    return [np.fft.irfft(coef * w**k, m, axis=0) for k in range(3)]


def record(kind: str, seed: int, *, duration: float = 20.0, force_rms: float = 0.2, position_rms: float = 20e-6,
           rms: float = 0.002, dof: int = 2) -> Recording:
    """One record of `duration` s at 1 kHz: 2 mm RMS per axis, `force_rms` N and `position_rms` m of white noise.
    `dof` 1: a joint, the first axis alone (K[:1, :1], B[:1, :1], M[:1, :1]; the same draws)."""
    # a stream of its own: default_rng([seed, 0]) is default_rng(seed), the one stochastic(seed=seed) draws its
    # displacement from, and the noise would be correlated with the input
    rng = np.random.default_rng([NOISE_STREAM, SPECTRA.index(kind), seed])
    m = int(round(duration * RATE))
    if kind == "stochastic":
        sched = stochastic(rms=rms, bandwidth=10.0, duration=duration, seed=seed)
        d, v, a = sched.displacement, sched.velocity, sched.acceleration
        m = d.shape[0]
    else:
        d, v, a = _shaped(kind, m, rng)
        s = rms / d.std(axis=0)
        d, v, a = d * s, v * s, a * s
    d, v, a = d[:, :dof], v[:, :dof], a[:, :dof]
    k, b, mass = K[:dof, :dof], B[:dof, :dof], M[:dof, :dof]
    force = -(d @ k.T + v @ b.T + a @ mass.T) + force_rms * rng.standard_normal((m, 2))[:, :dof]
    position = d + position_rms * rng.standard_normal((m, 2))[:, :dof]
    return Recording(t=np.arange(m) / RATE, position=position, force=force, commanded=d.copy(),
                     metadata={"source": f"{kind}-{seed}.csv"})

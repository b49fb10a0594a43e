"""An ankle-like joint with a parallel-cascade stretch reflex (Kearney, Stein & Parameswaran 1997).

One joint (an angle in rad, a torque in N m), moved exactly along a schedule by a stiff position servo
(the hydraulic actuators of the ankle studies are). The torque the joint exerts on the actuator is

    T(t) = T0 - K d - B d' - I d''                                  intrinsic: no delay
              - H(s) [G max(d'(t - tau), 0)]                        reflex: delayed, rectified, low-passed

with d the displacement from the posture: the intrinsic pathway a linear elastic, viscous and inertial
impedance, the reflex pathway a delay, a half-wave rectifier of the stretch velocity (positive velocity
stretches the muscle the reflex comes from) and a second-order low-pass H(s) = wn^2 / (s^2 + 2 zeta wn s
+ wn^2) of unit static gain (Kearney et al.'s reflex dynamics; with `reflex_corner` None the reflex is
the rectified delayed velocity times G, exactly the cascade estimator's model). The logs add the
`Noise` of the linear subject: torque-sensor noise (N m) and encoder noise (rad).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocols.budget import check_simulation
from protocols.errors import SubjectError
from protocols.recording import Recording
from protocols.schedule import Schedule

from .linear import Noise
from .subjects import Subject

__all__ = ["AnkleSubject", "ANKLE_DEFAULTS"]

#: A relaxed human ankle at a neutral angle (orders of magnitude of the ankle literature).
ANKLE_DEFAULTS = {"K": 150.0, "B": 1.5, "I": 0.02, "reflex_gain": 4.0, "reflex_delay": 0.04,
                  "reflex_corner": 3.5, "reflex_damping": 0.7}


def _positive(name: str, value, *, allow_zero: bool = True) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise SubjectError(f"invalid value for the ankle '{name}' parameter: expected a number {need}, but got {value!r}")
    return float(value)


@dataclass(frozen=True, eq=False)
class AnkleSubject(Subject):
    """A joint with intrinsic K (N m/rad), B (N m s/rad), I (kg m^2) and a rectified stretch reflex.

    Parameters
    ----------
    K, B, I : float
        Intrinsic stiffness, viscosity and inertia (defaults `ANKLE_DEFAULTS`).
    reflex_gain : float
        G, the reflex torque per rad/s of stretch velocity, N m s/rad (0: no reflex).
    reflex_delay : float
        tau, s (default 0.04, the ankle stretch reflex's latency).
    reflex_corner, reflex_damping : float or None, float
        Natural frequency (Hz) and damping of the reflex's low-pass; None for none.
    posture : float
        The joint angle at rest, rad.
    background_torque : float
        T0, N m.
    noise : Noise
        force_rms is the torque-sensor noise (N m), position_rms the encoder's (rad).
    """

    kind = "ankle"

    K: float = ANKLE_DEFAULTS["K"]
    B: float = ANKLE_DEFAULTS["B"]
    I: float = ANKLE_DEFAULTS["I"]  # noqa: E741 - the inertia's usual symbol
    reflex_gain: float = ANKLE_DEFAULTS["reflex_gain"]
    reflex_delay: float = ANKLE_DEFAULTS["reflex_delay"]
    reflex_corner: float | None = ANKLE_DEFAULTS["reflex_corner"]
    reflex_damping: float = ANKLE_DEFAULTS["reflex_damping"]
    posture: float = 0.0
    background_torque: float = 0.0
    noise: Noise = field(default_factory=lambda: Noise(force_rms=0.05, position_rms=1e-5))
    name: str = "ankle"

    def __post_init__(self) -> None:
        for n in ("K", "B", "I", "reflex_gain"):
            object.__setattr__(self, n, _positive(n, getattr(self, n)))
        object.__setattr__(self, "reflex_delay", _positive("reflex_delay", self.reflex_delay, allow_zero=False))
        if self.reflex_corner is not None:
            object.__setattr__(self, "reflex_corner", _positive("reflex_corner", self.reflex_corner, allow_zero=False))
        object.__setattr__(self, "reflex_damping", _positive("reflex_damping", self.reflex_damping, allow_zero=False))
        for n in ("posture", "background_torque"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)):
                raise SubjectError(f"invalid value for the ankle '{n}' parameter: expected a finite number, but got {v!r}")
        if not isinstance(self.noise, Noise):
            raise SubjectError(f"'noise' must be a Noise, but got {type(self.noise).__name__}")

    @property
    def dof(self) -> int:
        return 1

    def to_dict(self) -> dict[str, Any]:
        """The subject's JSON description (``"type": "ankle"``)."""
        return {"type": "ankle", "name": self.name, "K": self.K, "B": self.B, "I": self.I,
                "reflex_gain": self.reflex_gain, "reflex_delay": self.reflex_delay,
                "reflex_corner": self.reflex_corner, "reflex_damping": self.reflex_damping,
                "posture": self.posture, "background_torque": self.background_torque, "noise": self.noise.to_dict()}

    @classmethod
    def from_dict(cls, obj: dict[str, Any]) -> "AnkleSubject":
        """Build from `to_dict`'s JSON; unknown keys are an error."""
        if not isinstance(obj, dict):
            raise SubjectError(f"a subject must be a JSON object, but got {type(obj).__name__}")
        allowed = {"type", "name", "K", "B", "I", "reflex_gain", "reflex_delay", "reflex_corner", "reflex_damping",
                   "posture", "background_torque", "noise"}
        unknown = sorted(set(obj) - allowed)
        if unknown:
            raise SubjectError(f"ankle subject: unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(allowed))}")
        noise = obj.get("noise", {"force_rms": 0.05, "position_rms": 1e-5})
        if not isinstance(noise, dict) or set(noise) - {"force_rms", "position_rms", "force_bandwidth", "stiffness_cv"}:
            raise SubjectError(f"ankle subject: 'noise' must be an object with force_rms, position_rms and/or "
                               f"force_bandwidth, but got {noise!r}")
        kwargs = {k: obj[k] for k in allowed - {"type", "noise"} if k in obj}
        return cls(**kwargs, noise=Noise(**noise))

    def truth(self) -> dict[str, Any]:
        """Ground truth: the intrinsic K, B, M (= I) as 1x1 matrices, and the reflex."""
        return {"K": [[self.K]], "B": [[self.B]], "M": [[self.I]], "posture": [self.posture],
                "background_force": [self.background_torque],
                "reflex": {"gain": self.reflex_gain, "delay_s": self.reflex_delay, "corner_hz": self.reflex_corner,
                           "damping": self.reflex_damping, "nonlinearity": "rectify"}}

    def reflex_torque(self, t: NDArray[np.float64], velocity: NDArray[np.float64]) -> NDArray[np.float64]:
        """The reflex pathway's torque (N m, as the joint exerts it: opposing stretch) for the displacement
        velocity `velocity` (rad/s) at the times `t` (evenly spaced)."""
        if self.reflex_gain == 0:
            return np.zeros_like(velocity)
        delayed = np.interp(t - self.reflex_delay, t, velocity, left=0.0)
        drive = self.reflex_gain * np.maximum(delayed, 0.0)
        if self.reflex_corner is not None:
            from scipy import signal

            wn = 2.0 * np.pi * self.reflex_corner
            rate = (t.size - 1) / float(t[-1] - t[0])
            b, a = signal.bilinear([wn * wn], [1.0, 2.0 * self.reflex_damping * wn, wn * wn], fs=rate)
            drive = signal.lfilter(b, a, drive)
        return -drive

    def simulate(self, schedule: Schedule, *, seed: int | None = 0) -> Recording:
        """Run `schedule` (one degree of freedom) on this joint; returns the noisy Recording."""
        check_simulation(len(schedule.t), 1, "use a shorter protocol")
        if schedule.dof != 1:
            raise SubjectError(f"the ankle subject has one joint but the protocol moves {schedule.dof} coordinates: "
                               "use a protocol of dof 1")
        rng = np.random.default_rng(seed)
        t, d = schedule.t, schedule.displacement
        v, a = schedule.derivatives()
        torque = (self.background_torque - self.K * d - self.B * v - self.I * a
                  + self.reflex_torque(t, v[:, 0])[:, None])
        torque = torque + self.noise.force_noise(rng, t.size, schedule.rate, 1)
        commanded = self.posture + d
        position = commanded + rng.normal(0.0, self.noise.position_rms, d.shape)
        meta = {"subject": self.name, "subject_model": self.to_dict(), "posture": {"x": self.posture},
                "sampling_rate_hz": schedule.rate, "units": {"t": "s", "position": "rad", "force": "N*m"},
                "coordinates": "joint", "dof": 1, "force_sign": 1.0, "protocol": schedule.options, "seed": seed,
                "synthetic": True, "truth": self.truth()}
        return Recording(t=t, position=position, force=torque, commanded=commanded, epoch=schedule.epoch,
                         phase=schedule.phase, metadata=meta)

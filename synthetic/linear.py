"""The linear subject: an end-point impedance moved exactly along a schedule.

An ideal robot moves the hand along the commanded displacement d(t); the hand
exerts F(t) = F0 - K d - B d' - M d'' on the handle (N), and the logs add white
force-sensor noise and encoder noise. The schedule's exact derivatives are
used when it has them (generated schedules), else second-order differences.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocols.errors import SubjectError
from protocols.recording import Recording
from protocols.schedule import Schedule

from .chain import PlanarChain
from .joint_space import joint_to_endpoint_stiffness
from .subjects import Subject

__all__ = ["Noise", "LinearSubject", "DEFAULT_JOINT_STIFFNESS", "DEFAULT_JOINT_VISCOSITY"]

#: Joint stiffness of the default arm, N m/rad (DESIGN.md; Shadmehr & Mussa-Ivaldi 1994).
DEFAULT_JOINT_STIFFNESS = np.array([[15.0, 6.0], [6.0, 16.0]])
#: Joint viscosity of the default arm, N m s/rad.
DEFAULT_JOINT_VISCOSITY = np.array([[2.3, 0.9], [0.9, 2.4]])


def _mat2(name: str, value: ArrayLike) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise SubjectError(f"'{name}' must be a 2x2 matrix of numbers, but got {value!r}") from None
    if arr.shape != (2, 2) or not np.all(np.isfinite(arr)):
        raise SubjectError(f"'{name}' must be a finite 2x2 matrix, but got {value!r}")
    arr.setflags(write=False)
    return arr


def _vec2(name: str, value: ArrayLike) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise SubjectError(f"'{name}' must be 2 numbers, but got {value!r}") from None
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise SubjectError(f"'{name}' must be 2 finite numbers, but got {value!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Noise:
    """Measurement noise of the logs.

    Attributes
    ----------
    force_rms : float
        White force-sensor noise per axis, N RMS (default 0.1).
    position_rms : float
        Encoder noise per axis, m RMS (default 20e-6).
    """

    force_rms: float = 0.1
    position_rms: float = 20e-6

    def __post_init__(self) -> None:
        for name in ("force_rms", "position_rms"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise SubjectError(f"invalid value for the noise '{name}' parameter: expected >= 0, but got {v!r}")


@dataclass(frozen=True, eq=False)
class LinearSubject(Subject):
    """An end-point impedance: stiffness K (N/m), viscosity B (N s/m), mass M (kg).

    Parameters
    ----------
    K, B, M : array_like (2, 2)
        End-point stiffness, viscosity and apparent mass. Sign: F = F0 - K d - B d' - M d''.
    posture : array_like (2,)
        Hand position at rest, m (default (0, 0.45)).
    background_force : array_like (2,)
        F0, the force the hand exerts at rest, N (default 0).
    noise : Noise
        Log noise.
    name : str
        Subject label written into the metadata.
    info : dict
        Extra description (for example the arm and joint angles it was derived from).
    K_final : array_like (2, 2), optional
        When given, the stiffness changes linearly from K at the schedule's start
        to K_final at its end (a time-varying subject); the truth then has K_t.
    """

    K: NDArray[np.float64]
    B: NDArray[np.float64] = field(default_factory=lambda: np.zeros((2, 2)))
    M: NDArray[np.float64] = field(default_factory=lambda: np.zeros((2, 2)))
    posture: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.45]))
    background_force: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    noise: Noise = field(default_factory=Noise)
    name: str = "linear"
    info: dict[str, Any] = field(default_factory=dict)
    K_final: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        for n in ("K", "B", "M"):
            object.__setattr__(self, n, _mat2(n, getattr(self, n)))
        if self.K_final is not None:
            object.__setattr__(self, "K_final", _mat2("K_final", self.K_final))
        object.__setattr__(self, "posture", _vec2("posture", self.posture))
        object.__setattr__(self, "background_force", _vec2("background_force", self.background_force))
        if not isinstance(self.noise, Noise):
            raise SubjectError(f"'noise' must be a Noise, but got {type(self.noise).__name__}")

    @classmethod
    def from_arm(cls, q: ArrayLike, *, chain: PlanarChain | None = None,
                 joint_stiffness: ArrayLike = DEFAULT_JOINT_STIFFNESS,
                 joint_viscosity: ArrayLike = DEFAULT_JOINT_VISCOSITY,
                 noise: Noise | None = None, name: str = "arm-linearised") -> "LinearSubject":
        """The linearisation of a two-link arm at relative joint angles `q` (rad).

        K = J^-T R J^-1, B = J^-T R_v J^-1 and M = W^-1, the apparent mass matrix.
        """
        chain = chain or PlanarChain.two_link_arm()
        q = np.asarray(q, dtype=float)
        K = joint_to_endpoint_stiffness(joint_stiffness, q, chain)
        B = joint_to_endpoint_stiffness(joint_viscosity, q, chain)
        M = np.linalg.inv(chain.endpoint_mobility(q))
        info = {"from_arm": {"q_deg": np.degrees(q).tolist(), "lengths_m": chain.lengths.tolist(),
                             "joint_stiffness": np.asarray(joint_stiffness, float).tolist(),
                             "joint_viscosity": np.asarray(joint_viscosity, float).tolist()}}
        return cls(K=K, B=B, M=(M + M.T) / 2, posture=chain.endpoint(q), noise=noise or Noise(), name=name, info=info)

    def to_dict(self) -> dict[str, Any]:
        """The subject's JSON description (``"type": "linear"``)."""
        return {
            "type": "linear",
            "name": self.name,
            "K": self.K.tolist(),
            "B": self.B.tolist(),
            "M": self.M.tolist(),
            "posture": self.posture.tolist(),
            "background_force": self.background_force.tolist(),
            "noise": {"force_rms": self.noise.force_rms, "position_rms": self.noise.position_rms},
            **({"info": self.info} if self.info else {}),
            **({"K_final": self.K_final.tolist()} if self.K_final is not None else {}),
        }

    @classmethod
    def from_dict(cls, obj: dict[str, Any]) -> "LinearSubject":
        """Build from `to_dict`'s JSON. Unknown keys are an error, so typos do not pass silently."""
        if not isinstance(obj, dict):
            raise SubjectError(f"a subject must be a JSON object, but got {type(obj).__name__}")
        allowed = {"type", "name", "K", "B", "M", "posture", "background_force", "noise", "info", "K_final"}
        unknown = sorted(set(obj) - allowed)
        if unknown:
            raise SubjectError(f"linear subject: unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(allowed))}")
        if "K" not in obj:
            raise SubjectError("linear subject: 'K' (N/m, 2x2) is required")
        noise = obj.get("noise", {})
        if not isinstance(noise, dict) or set(noise) - {"force_rms", "position_rms"}:
            raise SubjectError(f"linear subject: 'noise' must be an object with force_rms and/or position_rms, but got {noise!r}")
        kwargs = {k: obj[k] for k in ("K", "B", "M", "posture", "background_force", "K_final") if k in obj}
        return cls(**kwargs, noise=Noise(**noise), name=str(obj.get("name", "linear")), info=dict(obj.get("info", {})))

    def truth(self) -> dict[str, Any]:
        """Ground truth for the metadata: K, B, M at the posture."""
        return {"K": self.K.tolist(), "B": self.B.tolist(), "M": self.M.tolist(),
                "posture": self.posture.tolist(), "background_force": self.background_force.tolist()}

    def simulate(self, schedule: Schedule, *, seed: int | None = 0) -> Recording:
        """Run `schedule` on this subject and return the noisy Recording.

        The seed goes into the metadata, with the subject, the schedule's options
        and the ground truth.
        """
        rng = np.random.default_rng(seed)
        t, d = schedule.t, schedule.displacement
        v, a = schedule.derivatives()
        if self.K_final is None:
            force = self.background_force - d @ self.K.T - v @ self.B.T - a @ self.M.T
        else:
            frac = (t - t[0]) / (t[-1] - t[0])
            k_t = self.K[None] + frac[:, None, None] * (self.K_final - self.K)[None]
            force = self.background_force - np.einsum("nij,nj->ni", k_t, d) - v @ self.B.T - a @ self.M.T
        force = force + rng.normal(0.0, self.noise.force_rms, force.shape)
        commanded = self.posture + d
        position = commanded + rng.normal(0.0, self.noise.position_rms, d.shape)
        meta = {
            "subject": self.name,
            "subject_model": self.to_dict(),
            "posture": {"x": float(self.posture[0]), "y": float(self.posture[1])},
            "sampling_rate_hz": schedule.rate,
            "units": {"t": "s", "position": "m", "force": "N"},
            "force_sign": 1.0,
            "protocol": schedule.options,
            "seed": seed,
            "synthetic": True,
            "truth": self.truth(),
        }
        if self.K_final is not None:
            frac = (t[::10] - t[0]) / (t[-1] - t[0])
            kt = self.K.ravel()[None] + frac[:, None] * (self.K_final - self.K).ravel()[None]
            meta["truth"]["K_t"] = np.column_stack([t[::10], kt]).tolist()  # rows t, Kxx, Kxy, Kyx, Kyy
        if "from_arm" in self.info:
            meta["posture"]["q_deg"] = self.info["from_arm"]["q_deg"]
            meta["link_lengths_m"] = self.info["from_arm"]["lengths_m"]
        return Recording(t=t, position=position, force=force, commanded=commanded,
                         epoch=schedule.epoch, phase=schedule.phase, metadata=meta)

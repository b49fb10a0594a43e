"""The linear subject: an end-point impedance moved exactly along a schedule.

An ideal robot moves the hand along the commanded displacement d(t); the hand
exerts F(t) = F0 - K d - B d' - M d'' on the handle (N), and the logs add
force-sensor noise (white, or coloured by a first-order low-pass) and white
encoder noise. With trial-to-trial variability (`Noise.stiffness_cv`) each
epoch's K is K g_i, g_i lognormal with mean 1 and coefficient of variation
`stiffness_cv` (the variability of co-contraction between trials). The
schedule's exact derivatives are used when it has them (every generated
schedule), else fourth-order central differences.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocols.budget import check_simulation
from protocols.errors import SubjectError
from protocols.recording import AXES, Recording
from protocols.schedule import Schedule

from .chain import DEFAULT_JOINT_STIFFNESS, DEFAULT_JOINT_VISCOSITY, PlanarChain
from .joint_space import joint_to_endpoint_stiffness
from .subjects import Subject

__all__ = ["Noise", "LinearSubject", "DEFAULT_JOINT_STIFFNESS", "DEFAULT_JOINT_VISCOSITY", "DEFAULT_POSTURE"]


def _matrix(name: str, value: ArrayLike, dof: int | None = None) -> NDArray[np.float64]:
    """A finite d x d matrix (d = `dof`, or 1, 2 or 3 when not yet known); a scalar is a 1x1."""
    shape = f"{dof}x{dof}" if dof else "1x1, 2x2 or 3x3"
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise SubjectError(f"'{name}' must be a {shape} matrix of numbers, but got {value!r}") from None
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    ok = arr.ndim == 2 and arr.shape[0] == arr.shape[1] and (arr.shape[0] == dof if dof else arr.shape[0] in (1, 2, 3))
    if not ok or not np.all(np.isfinite(arr)):
        raise SubjectError(f"'{name}' must be a finite {shape} matrix, but got {value!r}")
    arr.setflags(write=False)
    return arr


def _vector(name: str, value: ArrayLike, dof: int) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SubjectError(f"'{name}' must be {dof} number(s), but got {value!r}") from None
    if arr.shape != (dof,) or not np.all(np.isfinite(arr)):
        raise SubjectError(f"'{name}' must be {dof} finite number(s), but got {value!r}")
    arr.setflags(write=False)
    return arr


#: The rest position of each space when none is given: the joint at 0 rad, the hand 45 cm ahead.
DEFAULT_POSTURE = {1: (0.0,), 2: (0.0, 0.45), 3: (0.0, 0.45, 0.0)}


@dataclass(frozen=True)
class Noise:
    """Measurement noise of the logs.

    Attributes
    ----------
    force_rms : float
        Force-sensor noise per axis, N RMS (default 0.1).
    position_rms : float
        Encoder noise per axis, m RMS (default 20e-6), white.
    force_bandwidth : float or None
        None for white force noise (default); else the corner (Hz) of the
        first-order low-pass that colours it (autocorrelation
        exp(-2 pi f_c |tau|), as `ident.NoiseModel` assumes), still `force_rms` RMS.
    stiffness_cv : float
        Trial-to-trial variability: each epoch's K is scaled by a lognormal
        factor of mean 1 and this coefficient of variation (default 0).
    """

    force_rms: float = 0.1
    position_rms: float = 20e-6
    force_bandwidth: float | None = None
    stiffness_cv: float = 0.0

    def __post_init__(self) -> None:
        for name in ("force_rms", "position_rms", "stiffness_cv"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v >= 0):
                raise SubjectError(f"invalid value for the noise '{name}' parameter: expected >= 0, but got {v!r}")
        bw = self.force_bandwidth
        if bw is not None and not (isinstance(bw, (int, float)) and np.isfinite(bw) and bw > 0):
            raise SubjectError(f"invalid value for the noise 'force_bandwidth' parameter: expected > 0 Hz or null, but got {bw!r}")

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"force_rms": self.force_rms, "position_rms": self.position_rms}
        if self.force_bandwidth is not None:
            out["force_bandwidth"] = self.force_bandwidth
        if self.stiffness_cv:
            out["stiffness_cv"] = self.stiffness_cv
        return out

    def force_noise(self, rng: np.random.Generator, n: int, rate: float, dof: int = 2) -> NDArray[np.float64]:
        """(n, dof) force-sensor noise at `rate` Hz: white, or an exact-variance AR(1) for a coloured one."""
        white = rng.standard_normal((n, dof))
        if self.force_bandwidth is None:
            return self.force_rms * white
        from scipy import signal

        phi = float(np.exp(-2.0 * np.pi * self.force_bandwidth / rate))
        white[0] /= np.sqrt(1.0 - phi * phi)  # start in the stationary distribution
        ar = signal.lfilter([1.0], [1.0, -phi], white, axis=0)
        return self.force_rms * np.sqrt(1.0 - phi * phi) * ar

    def epoch_gains(self, rng: np.random.Generator, n_epochs: int) -> NDArray[np.float64]:
        """Lognormal stiffness factors of mean 1 and CV `stiffness_cv`, one per epoch."""
        if not self.stiffness_cv:
            return np.ones(n_epochs)
        s2 = np.log1p(self.stiffness_cv**2)
        return np.exp(np.sqrt(s2) * rng.standard_normal(n_epochs) - s2 / 2.0)


@dataclass(frozen=True, eq=False)
class LinearSubject(Subject):
    """An impedance of d = 1, 2 or 3 coordinates: stiffness K (N/m), viscosity B (N s/m), mass M (kg).

    Parameters
    ----------
    K, B, M : array_like (d, d)
        Stiffness, viscosity and apparent mass (d from K: 1x1 a joint or one axis, 2x2 the plane,
        3x3 space). Sign: F = F0 - K d - B d' - M d''. B and M default to zero.
    posture : array_like (d,)
        Position at rest, m (default `DEFAULT_POSTURE`: (0, 0.45) in the plane).
    background_force : array_like (d,)
        F0, the force the hand exerts at rest, N (default 0).
    coordinates : {'endpoint', 'joint'}
        'joint' for a single joint (d = 1): the position is an angle in rad, the force a torque in
        N m, K in N m/rad, B in N m s/rad and M an inertia in kg m^2.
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

    kind = "linear"

    K: NDArray[np.float64]
    B: NDArray[np.float64] | None = None
    M: NDArray[np.float64] | None = None
    posture: NDArray[np.float64] | None = None
    background_force: NDArray[np.float64] | None = None
    noise: Noise = field(default_factory=Noise)
    name: str = "linear"
    info: dict[str, Any] = field(default_factory=dict)
    K_final: NDArray[np.float64] | None = None
    coordinates: str = "endpoint"

    def __post_init__(self) -> None:
        k = _matrix("K", self.K)
        d = k.shape[0]
        object.__setattr__(self, "K", k)
        for n in ("B", "M"):
            v = getattr(self, n)
            object.__setattr__(self, n, _matrix(n, np.zeros((d, d)) if v is None else v, d))
        if self.K_final is not None:
            object.__setattr__(self, "K_final", _matrix("K_final", self.K_final, d))
        object.__setattr__(self, "posture", _vector("posture", DEFAULT_POSTURE[d] if self.posture is None
                                                    else self.posture, d))
        object.__setattr__(self, "background_force", _vector(
            "background_force", np.zeros(d) if self.background_force is None else self.background_force, d))
        if not isinstance(self.noise, Noise):
            raise SubjectError(f"'noise' must be a Noise, but got {type(self.noise).__name__}")
        if self.coordinates not in ("endpoint", "joint") or (self.coordinates == "joint" and d != 1):
            raise SubjectError(f"invalid value for the 'coordinates' parameter: expected 'endpoint', or 'joint' "
                               f"with a 1x1 K, but got {self.coordinates!r} with a {d}x{d} K")

    @property
    def dof(self) -> int:
        """The number of coordinates d (K is d x d)."""
        return int(self.K.shape[0])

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
            "noise": self.noise.to_dict(),
            **({"coordinates": self.coordinates} if self.coordinates != "endpoint" else {}),
            **({"info": self.info} if self.info else {}),
            **({"K_final": self.K_final.tolist()} if self.K_final is not None else {}),
        }

    @classmethod
    def from_dict(cls, obj: dict[str, Any]) -> "LinearSubject":
        """Build from `to_dict`'s JSON. Unknown keys are an error, so typos do not pass silently."""
        if not isinstance(obj, dict):
            raise SubjectError(f"a subject must be a JSON object, but got {type(obj).__name__}")
        allowed = {"type", "name", "K", "B", "M", "posture", "background_force", "noise", "info", "K_final", "coordinates"}
        unknown = sorted(set(obj) - allowed)
        if unknown:
            raise SubjectError(f"linear subject: unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(allowed))}")
        if "K" not in obj:
            raise SubjectError("linear subject: 'K' (N/m; 1x1, 2x2 or 3x3) is required")
        noise = obj.get("noise", {})
        if not isinstance(noise, dict) or set(noise) - {"force_rms", "position_rms", "force_bandwidth", "stiffness_cv"}:
            raise SubjectError("linear subject: 'noise' must be an object with force_rms, position_rms, force_bandwidth "
                               f"and/or stiffness_cv, but got {noise!r}")
        kwargs = {k: obj[k] for k in ("K", "B", "M", "posture", "background_force", "K_final", "coordinates")
                  if k in obj}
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
        check_simulation(len(schedule.t), 1, "use a shorter protocol")
        if schedule.dof != self.dof:
            raise SubjectError(f"the subject has {self.dof} coordinate(s) but the protocol moves {schedule.dof}: "
                               f"use a protocol of dof {self.dof}")
        rng = np.random.default_rng(seed)
        t, d = schedule.t, schedule.displacement
        v, a = schedule.derivatives()
        elastic = d @ self.K.T
        if self.K_final is not None:
            frac = (t - t[0]) / (t[-1] - t[0])
            k_t = self.K[None] + frac[:, None, None] * (self.K_final - self.K)[None]
            elastic = np.einsum("nij,nj->ni", k_t, d)
        if self.noise.stiffness_cv:
            gains = np.append(self.noise.epoch_gains(rng, max(len(schedule.epochs), 1)), 1.0)
            elastic = elastic * gains[np.where(schedule.epoch >= 0, schedule.epoch, -1)][:, None]
        force = self.background_force - elastic - v @ self.B.T - a @ self.M.T
        force = force + self.noise.force_noise(rng, t.size, schedule.rate, self.dof)
        commanded = self.posture + d
        position = commanded + rng.normal(0.0, self.noise.position_rms, d.shape)
        meta = {
            "subject": self.name,
            "subject_model": self.to_dict(),
            "posture": {axis: float(p) for axis, p in zip(AXES, self.posture)},
            "sampling_rate_hz": schedule.rate,
            "units": ({"t": "s", "position": "rad", "force": "N*m"} if self.coordinates == "joint"
                      else {"t": "s", "position": "m", "force": "N"}),
            "coordinates": self.coordinates,
            "dof": self.dof,
            "force_sign": 1.0,
            "protocol": schedule.options,
            "seed": seed,
            "synthetic": True,
            "truth": self.truth(),
        }
        if self.K_final is not None:
            frac = (t[::10] - t[0]) / (t[-1] - t[0])
            kt = self.K.ravel()[None] + frac[:, None] * (self.K_final - self.K).ravel()[None]
            meta["truth"]["K_t"] = np.column_stack([t[::10], kt]).tolist()  # rows t, then K row by row
        if "from_arm" in self.info:
            meta["posture"]["q_deg"] = self.info["from_arm"]["q_deg"]
            meta["link_lengths_m"] = self.info["from_arm"]["lengths_m"]
        return Recording(t=t, position=position, force=force, commanded=commanded,
                         epoch=schedule.epoch, phase=schedule.phase, metadata=meta)

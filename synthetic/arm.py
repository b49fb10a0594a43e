"""The arm subject: a planar linkage with muscles, reflexes, a stiff robot and realistic noise.

- Muscles have constant moment arms A (one row per muscle, m or m/rad), so
  the intrinsic joint stiffness is R = c A^T diag(k) A and the viscosity
  R_v = c A^T diag(k_v) A, c the coactivation. The default groups of Fig. 3 are
  single-joint shoulder (1, 0), single-joint elbow (0, 1) and two-joint (1, 1)
  with unit moment arms; DESIGN.md's arm has k = (9, 10, 6) N m/rad, giving
  R = [[15, 6], [6, 16]], and k_v = (1.4, 1.5, 0.9), giving
  R_v = [[2.3, 0.9], [0.9, 2.4]] N m s/rad.
- Reflexes: T = -G_p dq(t - d) - G_v g(dqdot(t - d)) about the equilibrium,
  delay d (default 25 ms); g is the identity, or with ``"rectify": "velocity"``
  the half-wave rectification max(., 0) of each joint's velocity, as spindles
  respond to stretch in one direction only (a Hammerstein reflex pathway).
  Unequal heteronymous gains, G_p[0, 1] != G_p[1, 0], are the only source of curl.
- The robot is a stiff position servo (default 30 kN/m, 100 N s/m) between the
  commanded handle position and the hand; the logged force is the force the
  hand exerts on the handle.
- Ground truth at the posture: R_total = R + G_p, K = J^-T R_total J^-1,
  B = J^-T (R_v + G_v) J^-1 (the delay ignored), M = W^-1; and per pathway
  K_intrinsic = J^-T R J^-1, B_intrinsic = J^-T R_v J^-1, K_reflex = J^-T G_p J^-1,
  B_reflex = J^-T G_v J^-1 (the velocity gain before any rectification),
  reflex_delay_s and reflex_rectify.

JSON (``"type": "arm"``), every key optional but ``type``::

    {"type": "arm", "name": "S01",
     "chain": {"lengths": [0.33, 0.34], "masses": [1.93, 1.52],
               "inertias": [0.0141, 0.0188], "com": [0.165, 0.19]},
     "posture": {"q_deg": [45, 90]},            # or {"hand": [x, y]} (m, elbow flexed)
     "muscles": {"moment_arms": [[1, 0], [0, 1], [1, 1]],
                 "stiffness": [9, 10, 6], "viscosity": [1.4, 1.5, 0.9],
                 "coactivation": 1.0},
     "reflex": {"position_gain": [[0, 0], [0, 0]], "velocity_gain": [[0, 0], [0, 0]],
                "delay": 0.025, "rectify": null},  # or "velocity"
     "robot": {"stiffness": 30000, "damping": 100},
     "noise": {"force_rms": 0.1, "position_rms": 2e-5, "drift_rms": 0.0,
               "drift_bandwidth": 0.1, "tremor_amplitude": 0.0,
               "tremor_frequency": 10.0, "stiffness_cv": 0.0},
     "movement": null}                          # or {"target": [x, y], "start": 1.0, "duration": 0.6}
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocols.errors import SubjectError, plain

from .chain import PlanarChain
from .joint_space import joint_to_endpoint_stiffness
from .subjects import Subject

__all__ = ["Muscles", "Reflex", "Robot", "ArmNoise", "Movement", "ArmSubject", "DEFAULT_GROUPS"]

#: Moment arms of the groups of Fig. 3: single-joint shoulder, single-joint elbow, two-joint.
DEFAULT_GROUPS = ((1.0, 0.0), (0.0, 1.0), (1.0, 1.0))


def _matrix(name: str, value, shape: tuple[int, ...]) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise SubjectError(f"'{name}' must be numbers, but got {plain(value)}") from None
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise SubjectError(f"'{name}' must be finite with shape {shape}, but got {plain(value)}")
    arr.setflags(write=False)
    return arr


def _from(cls, obj: Any, where: str):
    if obj is None:
        return cls()
    if not isinstance(obj, dict):
        raise SubjectError(f"arm subject: '{where}' must be an object, but got {type(obj).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(obj) - names)
    if unknown:
        raise SubjectError(f"arm subject: unknown key(s) in '{where}': {', '.join(unknown)}; expected {', '.join(sorted(names))}")
    return cls(**obj)


def _nonneg(where: str, **values: float) -> None:
    for name, v in values.items():
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
            raise SubjectError(f"invalid value for '{where}.{name}': expected a number >= 0, but got {plain(v)}")


@dataclass(frozen=True, eq=False)
class Muscles:
    """Muscle groups with constant moment arms (rows of `moment_arms`), stiffness and viscosity per group."""

    moment_arms: Any = DEFAULT_GROUPS
    stiffness: Any = (9.0, 10.0, 6.0)
    viscosity: Any = (1.4, 1.5, 0.9)
    coactivation: float = 1.0

    def __post_init__(self) -> None:
        a = np.array(self.moment_arms, dtype=float)
        if a.ndim != 2 or not np.all(np.isfinite(a)):
            raise SubjectError(f"'muscles.moment_arms' must be a matrix (muscles x joints), but got {plain(self.moment_arms)}")
        object.__setattr__(self, "moment_arms", a)
        for name in ("stiffness", "viscosity"):
            v = _matrix(f"muscles.{name}", getattr(self, name), (a.shape[0],))
            if np.any(v < 0):
                raise SubjectError(f"'muscles.{name}' must be non-negative (muscles only pull), but got {v.tolist()}")
            object.__setattr__(self, name, v)
        _nonneg("muscles", coactivation=self.coactivation)

    def joint_stiffness(self) -> NDArray[np.float64]:
        """R = c A^T diag(k) A, N m/rad."""
        return self.coactivation * self.moment_arms.T @ (self.stiffness[:, None] * self.moment_arms)

    def joint_viscosity(self) -> NDArray[np.float64]:
        """R_v = c A^T diag(k_v) A, N m s/rad."""
        return self.coactivation * self.moment_arms.T @ (self.viscosity[:, None] * self.moment_arms)

    def to_dict(self) -> dict[str, Any]:
        return {"moment_arms": self.moment_arms.tolist(), "stiffness": self.stiffness.tolist(),
                "viscosity": self.viscosity.tolist(), "coactivation": self.coactivation}


@dataclass(frozen=True, eq=False)
class Reflex:
    """Delayed joint feedback about the equilibrium: gains N m/rad and N m s/rad, delay s."""

    position_gain: Any = ((0.0, 0.0), (0.0, 0.0))
    velocity_gain: Any = ((0.0, 0.0), (0.0, 0.0))
    delay: float = 0.025
    rectify: str | None = None  # None, or "velocity": the velocity pathway sees max(dqdot, 0)

    def __post_init__(self) -> None:
        gp = np.array(self.position_gain, dtype=float)
        n = gp.shape[0] if gp.ndim == 2 else -1
        object.__setattr__(self, "position_gain", _matrix("reflex.position_gain", gp, (n, n)))
        object.__setattr__(self, "velocity_gain", _matrix("reflex.velocity_gain", self.velocity_gain, (n, n)))
        _nonneg("reflex", delay=self.delay)
        if self.rectify not in (None, "velocity"):
            raise SubjectError(f"'reflex.rectify' must be null or \"velocity\", but got {plain(self.rectify)}")

    def to_dict(self) -> dict[str, Any]:
        return {"position_gain": self.position_gain.tolist(), "velocity_gain": self.velocity_gain.tolist(),
                "delay": self.delay, "rectify": self.rectify}


@dataclass(frozen=True)
class Robot:
    """The manipulandum's position servo: stiffness N/m and damping N s/m."""

    stiffness: float = 30_000.0
    damping: float = 100.0

    def __post_init__(self) -> None:
        _nonneg("robot", stiffness=self.stiffness, damping=self.damping)
        if self.stiffness == 0:
            raise SubjectError("'robot.stiffness' must be positive: a servo with no stiffness does not displace the hand")


@dataclass(frozen=True)
class ArmNoise:
    """Sensor noise and variability (all seeded).

    force_rms (N), position_rms (m): white noise on the logged force and position.
    drift_rms (N), drift_bandwidth (Hz): slow baseline force drift, low-passed Gaussian noise.
    tremor_amplitude (N), tremor_frequency (Hz): a sinusoidal hand force of random phase.
    stiffness_cv: trial-to-trial coefficient of variation of the muscle stiffness (lognormal).
    """

    force_rms: float = 0.1
    position_rms: float = 20e-6
    drift_rms: float = 0.0
    drift_bandwidth: float = 0.1
    tremor_amplitude: float = 0.0
    tremor_frequency: float = 10.0
    stiffness_cv: float = 0.0

    def __post_init__(self) -> None:
        _nonneg("noise", **{f.name: getattr(self, f.name) for f in fields(self)})


@dataclass(frozen=True)
class Movement:
    """A minimum-jerk virtual trajectory of the hand to `target` (m), from `start` (s) over `duration` (s)."""

    target: tuple[float, float]
    start: float = 1.0
    duration: float = 0.6

    def __post_init__(self) -> None:
        object.__setattr__(self, "target", tuple(_matrix("movement.target", self.target, (2,)).tolist()))
        _nonneg("movement", start=self.start, duration=self.duration)
        if self.duration == 0:
            raise SubjectError("'movement.duration' must be positive")


@dataclass(frozen=True, eq=False)
class ArmSubject(Subject):
    """A synthetic subject: chain, posture, muscles, reflexes, robot, noise and optional movement.

    ``simulate(schedule, seed=...)`` runs it through `synthetic.simulator.simulate`, which registers itself.
    """

    kind = "arm"

    chain: PlanarChain = field(default_factory=PlanarChain.two_link_arm)
    q0: Any = (np.radians(45.0), np.radians(90.0))
    muscles: Muscles = field(default_factory=Muscles)
    reflex: Reflex = field(default_factory=Reflex)
    robot: Robot = field(default_factory=Robot)
    noise: ArmNoise = field(default_factory=ArmNoise)
    movement: Movement | None = None
    name: str = "arm"

    def __post_init__(self) -> None:
        n = self.chain.n_links
        object.__setattr__(self, "q0", _matrix("posture", self.q0, (n,)))
        if self.muscles.moment_arms.shape[1] != n:
            raise SubjectError(f"'muscles.moment_arms' must have {n} columns (one per joint), "
                               f"but has {self.muscles.moment_arms.shape[1]}")
        if self.reflex.position_gain.shape != (n, n):
            raise SubjectError(f"reflex gains must be {n}x{n}, but got {self.reflex.position_gain.shape}")
        if self.movement is not None and n != 2:
            raise SubjectError("movement needs a two-link chain (the virtual trajectory uses two-link inverse kinematics)")

    # -- mechanics at the posture ------------------------------------------------
    @property
    def hand(self) -> NDArray[np.float64]:
        """Hand position at the posture, m."""
        return self.chain.endpoint(self.q0)

    def joint_stiffness(self, *, reflex: bool = True) -> NDArray[np.float64]:
        """R (N m/rad): muscles, plus the reflex position gains when `reflex`."""
        r = self.muscles.joint_stiffness()
        return r + self.reflex.position_gain if reflex else r

    def joint_viscosity(self, *, reflex: bool = True) -> NDArray[np.float64]:
        r = self.muscles.joint_viscosity()
        return r + self.reflex.velocity_gain if reflex else r

    def endpoint_stiffness(self, q: Any = None) -> NDArray[np.float64]:
        """K = J^-T (R + G_p) J^-1 at q (default the posture), N/m."""
        return joint_to_endpoint_stiffness(self.joint_stiffness(), self.q0 if q is None else q, self.chain)

    def truth(self) -> dict[str, Any]:
        """Ground truth at the posture (SI)."""
        q = self.q0
        K = self.endpoint_stiffness()
        B = joint_to_endpoint_stiffness(self.joint_viscosity(), q, self.chain)
        M = np.linalg.inv(self.chain.endpoint_mobility(q))
        to_end = lambda r: joint_to_endpoint_stiffness(r, q, self.chain).tolist()  # noqa: E731
        return {"K": K.tolist(), "B": B.tolist(), "M": ((M + M.T) / 2).tolist(), "R": self.joint_stiffness().tolist(),
                "R_intrinsic": self.joint_stiffness(reflex=False).tolist(),
                "reflex_position_gain": self.reflex.position_gain.tolist(),
                "reflex_velocity_gain": self.reflex.velocity_gain.tolist(),
                "K_intrinsic": to_end(self.joint_stiffness(reflex=False)),
                "B_intrinsic": to_end(self.joint_viscosity(reflex=False)),
                "K_reflex": to_end(self.reflex.position_gain), "B_reflex": to_end(self.reflex.velocity_gain),
                "reflex_delay_s": self.reflex.delay, "reflex_rectify": self.reflex.rectify,
                "q_deg": np.degrees(q).tolist(), "posture": self.hand.tolist()}

    # -- JSON ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        c = self.chain
        out = {"type": "arm", "name": self.name,
               "chain": {"lengths": c.lengths.tolist(), "masses": c.masses.tolist(),
                         "inertias": c.inertias.tolist(), "com": c.com.tolist()},
               "posture": {"q_deg": np.degrees(self.q0).tolist()},
               "muscles": self.muscles.to_dict(), "reflex": self.reflex.to_dict(),
               "robot": {"stiffness": self.robot.stiffness, "damping": self.robot.damping},
               "noise": {f.name: getattr(self.noise, f.name) for f in fields(self.noise)},
               "movement": None if self.movement is None else {"target": list(self.movement.target),
                                                               "start": self.movement.start,
                                                               "duration": self.movement.duration}}
        return out

    @classmethod
    def from_dict(cls, obj: dict[str, Any]) -> "ArmSubject":
        if not isinstance(obj, dict):
            raise SubjectError(f"a subject must be a JSON object, but got {type(obj).__name__}")
        allowed = {"type", "name", "chain", "posture", "muscles", "reflex", "robot", "noise", "movement"}
        unknown = sorted(set(obj) - allowed)
        if unknown:
            raise SubjectError(f"arm subject: unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(allowed))}")
        chain_obj = obj.get("chain")
        if chain_obj is None:
            chain = PlanarChain.two_link_arm()
        elif isinstance(chain_obj, dict) and set(chain_obj) <= {"lengths", "masses", "inertias", "com", "density"}:
            if set(chain_obj) <= {"lengths", "density"}:
                chain = PlanarChain.uniform_rods(chain_obj.get("lengths", [0.33, 0.34]), chain_obj.get("density", 1.0))
            else:
                missing = {"lengths", "masses", "inertias", "com"} - set(chain_obj)
                if missing:
                    raise SubjectError(f"arm subject: 'chain' lacks {', '.join(sorted(missing))} (or give only lengths and density)")
                chain = PlanarChain(**{k: chain_obj[k] for k in ("lengths", "masses", "inertias", "com")})
        else:
            raise SubjectError("arm subject: 'chain' must be an object with lengths, masses, inertias, com (or lengths, density)")
        posture = obj.get("posture", {"q_deg": [45.0, 90.0]})
        if not isinstance(posture, dict) or len(set(posture) & {"q_deg", "hand"}) != 1 or set(posture) - {"q_deg", "hand", "elbow"}:
            raise SubjectError("arm subject: 'posture' must be {\"q_deg\": [...]} or {\"hand\": [x, y]}")
        if "q_deg" in posture:
            q0 = np.radians(_matrix("posture.q_deg", posture["q_deg"], (chain.n_links,)))
        else:
            q0 = chain.inverse_kinematics(posture["hand"], elbow=int(posture.get("elbow", 1)))
        muscles = obj.get("muscles")
        if isinstance(muscles, dict) and "moment_arms" not in muscles and chain.n_links != 2:
            raise SubjectError("arm subject: a chain of other than two links needs 'muscles.moment_arms'")
        reflex = obj.get("reflex")
        if reflex is None and chain.n_links != 2:
            reflex = {"position_gain": np.zeros((chain.n_links,) * 2).tolist(),
                      "velocity_gain": np.zeros((chain.n_links,) * 2).tolist()}
        mv = obj.get("movement")
        return cls(chain=chain, q0=q0, muscles=_from(Muscles, muscles, "muscles"), reflex=_from(Reflex, reflex, "reflex"),
                   robot=_from(Robot, obj.get("robot"), "robot"), noise=_from(ArmNoise, obj.get("noise"), "noise"),
                   movement=None if mv is None else _from(Movement, mv, "movement"), name=str(obj.get("name", "arm")))

    def with_(self, **changes) -> "ArmSubject":
        """A copy with some fields replaced."""
        return replace(self, **changes)


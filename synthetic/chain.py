"""Planar n-link chains: kinematics, Jacobians, mass matrix and end-point mobility.

Joint angles are relative (each link's angle to the previous link; the first
to +x), in radians, as in the paper's eqs. (A15)-(A16). The base (shoulder) is
at the origin. The end-point mobility is W = J M^-1 J^T (Appendix IV, eq. A54)
and the apparent mass along a unit vector u is 1 / (u^T W u).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocols.errors import SubjectError, plain

__all__ = ["PlanarChain", "TWO_LINK_ARM", "DEFAULT_JOINT_STIFFNESS", "DEFAULT_JOINT_VISCOSITY"]


def _vector(name: str, value: ArrayLike, n: int | None = None) -> NDArray[np.float64]:
    arr = np.array(value, dtype=float).ravel()
    if arr.size == 0 or not np.all(np.isfinite(arr)) or (n is not None and arr.size != n):
        want = f"{n} finite values" if n is not None else "finite values"
        raise SubjectError(f"invalid value for the '{name}' parameter: expected {want}, but got {value!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class PlanarChain:
    """A planar serial chain of rigid links with revolute joints.

    Parameters
    ----------
    lengths : array_like, shape (n,)
        Link lengths from the base, m.
    masses : array_like, shape (n,)
        Link masses, kg.
    inertias : array_like, shape (n,)
        Moments of inertia of each link about its centre of mass, kg m^2.
    com : array_like, shape (n,)
        Distance of each centre of mass from the link's proximal joint, m.
    """

    lengths: NDArray[np.float64]
    masses: NDArray[np.float64]
    inertias: NDArray[np.float64]
    com: NDArray[np.float64]

    def __post_init__(self) -> None:
        lengths = _vector("lengths", self.lengths)
        n = lengths.size
        object.__setattr__(self, "lengths", lengths)
        for name in ("masses", "inertias", "com"):
            object.__setattr__(self, name, _vector(name, getattr(self, name), n))
        if np.any(lengths <= 0) or np.any(self.masses < 0) or np.any(self.inertias < 0):
            raise SubjectError("link lengths must be positive and masses and inertias non-negative")

    @classmethod
    def uniform_rods(cls, lengths: ArrayLike, density: float = 1.0) -> "PlanarChain":
        """A chain of uniform rods of linear density `density` (kg/m)."""
        lengths = _vector("lengths", lengths)
        masses = density * lengths
        return cls(lengths=lengths, masses=masses, inertias=masses * lengths**2 / 12.0, com=lengths / 2.0)

    @classmethod
    def two_link_arm(cls) -> "PlanarChain":
        """The default human arm (Shadmehr & Mussa-Ivaldi 1994): upper arm and forearm."""
        return cls(lengths=[0.33, 0.34], masses=[1.93, 1.52], inertias=[0.0141, 0.0188], com=[0.165, 0.19])

    @property
    def n_links(self) -> int:
        return int(self.lengths.size)

    def _q(self, q: ArrayLike) -> NDArray[np.float64]:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n_links,) or not np.all(np.isfinite(q)):
            raise SubjectError(f"joint angles must be {self.n_links} finite values (rad), but got {plain(q)}")
        return q

    def link_angles(self, q: ArrayLike) -> NDArray[np.float64]:
        """Absolute angle of each link from +x, rad."""
        return np.cumsum(self._q(q))

    def joint_positions(self, q: ArrayLike) -> NDArray[np.float64]:
        """Positions of the base, each joint and the end-point, shape (n + 1, 2), m."""
        phi = self.link_angles(q)
        steps = self.lengths[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
        return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])

    def endpoint(self, q: ArrayLike) -> NDArray[np.float64]:
        """End-point position (x, y), m."""
        return self.joint_positions(q)[-1]

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """J = dx/dq, shape (2, n), m/rad (eq. A19 for two links)."""
        phi = self.link_angles(q)
        cols = self.lengths[:, None] * np.column_stack([-np.sin(phi), np.cos(phi)])  # d x_i / d phi_i
        # x depends on q_j through every link i >= j
        return np.cumsum(cols[::-1], axis=0)[::-1].T

    def hessian(self, q: ArrayLike) -> NDArray[np.float64]:
        """Second derivatives d^2 x_m / dq_j dq_k, shape (2, n, n), m/rad^2."""
        phi = self.link_angles(q)
        terms = self.lengths[:, None] * np.column_stack([-np.cos(phi), -np.sin(phi)])  # (n, 2)
        tail = np.cumsum(terms[::-1], axis=0)[::-1]  # sum over links i >= j
        idx = np.maximum.outer(np.arange(self.n_links), np.arange(self.n_links))
        return np.moveaxis(tail[idx], -1, 0)

    def _com_jacobians(self, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Jacobians of each centre of mass, (n, 2, n), and of each link's angle, (n, n)."""
        phi = self.link_angles(q)
        n = self.n_links
        u = np.column_stack([-np.sin(phi), np.cos(phi)])  # d(unit vector)/dphi, (n, 2)
        jc = np.zeros((n, 2, n))
        for i in range(n):
            # link i's centre of mass: sum_{k<i} l_k e_k + c_i e_i ; e_k depends on q_j for j <= k
            arm = np.where(np.arange(n) < i, self.lengths, 0.0)
            arm[i] = self.com[i]
            contrib = arm[:, None] * u  # (n, 2): d com_i / d phi_k
            jc[i] = np.cumsum(contrib[::-1], axis=0)[::-1].T
        jw = np.tril(np.ones((n, n)))  # phi_i = sum_{j <= i} q_j
        return jc, jw

    def mass_matrix(self, q: ArrayLike) -> NDArray[np.float64]:
        """Joint-space inertia matrix M(q), shape (n, n), kg m^2."""
        jc, jw = self._com_jacobians(q)
        m = np.einsum("i,iaj,iak->jk", self.masses, jc, jc)
        return m + np.einsum("i,ij,ik->jk", self.inertias, jw, jw)

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> NDArray[np.float64]:
        """Coriolis and centrifugal torque c(q, qdot), shape (n,), N m: M(q) qddot + c = tau."""
        from .batch import BatchChain

        qd = np.asarray(qd, dtype=float)
        if qd.shape != (self.n_links,):
            raise SubjectError(f"joint velocities must be {self.n_links} values (rad/s), but got {qd!r}")
        _, c, _, _, _ = BatchChain.stack([self]).dynamics(self._q(q)[None], qd[None])
        return c[0]

    def endpoint_mobility(self, q: ArrayLike) -> NDArray[np.float64]:
        """End-point mobility W = J M^-1 J^T, shape (2, 2), 1/kg (eq. A54)."""
        j = self.jacobian(q)
        return j @ np.linalg.solve(self.mass_matrix(q), j.T)

    def apparent_mass(self, q: ArrayLike, direction: ArrayLike) -> float:
        """Apparent end-point mass along `direction`, kg: 1 / (u^T W u).

        `direction` is a 2-vector (normalised here) or a scalar angle from +x in radians.
        """
        d = np.asarray(direction, dtype=float)
        u = np.array([np.cos(d), np.sin(d)]) if d.ndim == 0 else d.ravel()
        norm = np.hypot(*u) if u.size == 2 else 0.0
        if not norm > 0:
            raise SubjectError(f"direction must be a non-zero 2-vector or an angle in rad, but got {direction!r}")
        u = u / norm
        return float(1.0 / (u @ self.endpoint_mobility(q) @ u))

    def inverse_kinematics(self, point: ArrayLike, *, elbow: int = 1) -> NDArray[np.float64]:
        """Joint angles (q1, q2), rad, that put a two-link end-point at `point` (m).

        ``elbow=+1`` takes the solution with q2 >= 0 (a right arm's flexed elbow), -1 the other.

        Raises
        ------
        SubjectError
            If the chain has not two links or the point is out of reach.
        """
        if self.n_links != 2:
            raise SubjectError(f"two-link inverse kinematics needs a 2-link chain, but this one has {self.n_links}")
        if elbow not in (1, -1):
            raise SubjectError(f"invalid value for the 'elbow' parameter: expected 1 or -1, but got {elbow!r}")
        x, y = _vector("point", point, 2)
        l1, l2 = self.lengths
        c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        if not -1.0 - 1e-12 <= c2 <= 1.0 + 1e-12:
            raise SubjectError(f"point ({x:g}, {y:g}) m is out of reach of links {l1:g}, {l2:g} m")
        q2 = elbow * np.arccos(np.clip(c2, -1.0, 1.0))
        q1 = np.arctan2(y, x) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
        return np.array([q1, q2])


TWO_LINK_ARM = PlanarChain.two_link_arm()

#: Joint stiffness of the default arm, N m/rad (DESIGN.md; Shadmehr & Mussa-Ivaldi 1994).
DEFAULT_JOINT_STIFFNESS = np.array([[15.0, 6.0], [6.0, 16.0]])
#: Joint viscosity of the default arm, N m s/rad.
DEFAULT_JOINT_VISCOSITY = np.array([[2.3, 0.9], [0.9, 2.4]])

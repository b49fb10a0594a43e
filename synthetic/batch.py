"""Planar n-link dynamics vectorised over a batch axis (trials, subjects).

Arrays carry a leading batch axis B: joint angles q (B, n) (relative, rad),
link parameters (B, n). With phi = cumsum(q) the links' absolute angles,
e_l = (cos phi_l, sin phi_l) and u_l = (-sin phi_l, cos phi_l):

- centre of mass of link i: sum_l a_il e_l, a_il = length_l (l < i), com_i (l = i);
- its Jacobian column j: sum_{j <= l <= i} a_il u_l;
- M(q) = sum_i m_i Jc_i^T Jc_i + I_i w_i w_i^T, w_i = d phi_i / dq = [j <= i];
- the Coriolis/centrifugal torque c(q, qdot) = sum_i m_i Jc_i^T (-sum_l a_il e_l phidot_l^2),
  the velocity-product part of each centre of mass's acceleration (rotation adds none).

So M(q) qddot + c(q, qdot) = tau.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["BatchChain"]


@dataclass(frozen=True, eq=False)
class BatchChain:
    """Link parameters of B chains with n links each (arrays of shape (B, n))."""

    lengths: NDArray[np.float64]
    masses: NDArray[np.float64]
    inertias: NDArray[np.float64]
    com: NDArray[np.float64]

    @classmethod
    def stack(cls, chains) -> "BatchChain":
        return cls(*(np.stack([getattr(c, f) for c in chains]) for f in ("lengths", "masses", "inertias", "com")))

    def __post_init__(self) -> None:
        b, n = self.lengths.shape
        lower = np.tril(np.ones((n, n)), -1)  # l < i
        arms = lower[None] * self.lengths[:, None, :] + np.eye(n)[None] * self.com[:, :, None]  # (B, i, l)
        upper = np.triu(np.ones((n, n)))  # [j <= l]
        w = np.tril(np.ones((n, n)))  # w_ij = [j <= i]
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("_arms", arms)
        set_("_ua", arms[:, :, :, None] * upper.T[None, None])  # (B, i, l, j): arms_il [j <= l]
        set_("_upper_t", upper.T)
        set_("_sqrt_m", np.sqrt(self.masses))
        set_("_rot", np.einsum("bi,ij,ik->bjk", self.inertias, w, w))
        if n == 2:  # `_dynamics2`'s constants
            (l1, l2), (m1, m2), (i1, i2), (r1, r2) = self.lengths.T, self.masses.T, self.inertias.T, self.com.T
            m22 = i2 + m2 * r2 * r2
            set_("_a2", m2 * l1 * r2)
            set_("_m_at_right_angle", np.stack([i1 + m1 * r1 * r1 + m2 * l1 * l1 + m22, m22, m22, m22], axis=1))
            trig = np.zeros((b, 4, 6))  # (cos phi1, sin phi1, cos phi2, sin phi2) -> (J00, J01, J10, J11, x, y)
            trig[:, 1, 0], trig[:, 3, 0], trig[:, 3, 1] = -l1, -l2, -l2
            trig[:, 0, 2], trig[:, 2, 2], trig[:, 2, 3] = l1, l2, l2
            trig[:, 0, 4], trig[:, 2, 4], trig[:, 1, 5], trig[:, 3, 5] = l1, l2, l1, l2
            set_("_trig2", trig)

    @property
    def n_links(self) -> int:
        return int(self.lengths.shape[1])

    def endpoint(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """(B, 2), m."""
        phi = np.cumsum(q, axis=1)
        return np.stack([np.sum(self.lengths * np.cos(phi), 1), np.sum(self.lengths * np.sin(phi), 1)], axis=1)

    def jacobian(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """(B, 2, n), m/rad."""
        phi = np.cumsum(q, axis=1)
        cols = np.stack([-self.lengths * np.sin(phi), self.lengths * np.cos(phi)], axis=1)  # (B, 2, l)
        return cols @ self._upper_t

    def dynamics(self, q: NDArray[np.float64], qd: NDArray[np.float64]):
        """(M (B, n, n), c (B, n), J (B, 2, n), endpoint (B, 2), endpoint velocity (B, 2)) at (q, qdot)."""
        return self._dynamics2(q, qd) if q.shape[1] == 2 else self._dynamics(q, qd)

    def _dynamics(self, q: NDArray[np.float64], qd: NDArray[np.float64]):
        """`dynamics` of any number of links, from the products of the module docstring."""
        b, n = q.shape
        phi = np.cumsum(q, axis=1)
        phid2 = np.cumsum(qd, axis=1) ** 2
        cs, sn = np.cos(phi), np.sin(phi)
        u = np.empty((b, 2, n))
        u[:, 0], u[:, 1] = -sn, cs
        jc = u[:, None] @ self._ua  # (B, i, 2, j): Jacobians of the centres of mass
        jm = (self._sqrt_m[:, :, None, None] * jc).reshape(b, 2 * n, n)
        m = jm.transpose(0, 2, 1) @ jm + self._rot
        e_w = np.empty((b, n, 2))
        e_w[:, :, 0], e_w[:, :, 1] = cs * phid2, sn * phid2
        bias = -(self._arms @ e_w)  # (B, i, 2): velocity-product accelerations of the centres of mass
        c = (jm.transpose(0, 2, 1) @ (self._sqrt_m[:, :, None] * bias).reshape(b, 2 * n, 1))[:, :, 0]
        lu = self.lengths[:, None, :] * u
        jac = lu @ self._upper_t
        x = np.empty((b, 2))
        x[:, 0], x[:, 1] = np.sum(self.lengths * cs, 1), np.sum(self.lengths * sn, 1)
        return m, c, jac, x, (jac @ qd[:, :, None])[:, :, 0]

    def _dynamics2(self, q: NDArray[np.float64], qd: NDArray[np.float64]):
        """`dynamics` of two links in closed form, the same to 1e-15 (the simulator calls it four times a
        Runge-Kutta step: 29 us a call for 3 chains against the general products' 57). With a = m2 l1 r2:
        M = M(q2 = 90 deg) + a cos q2 [[2, 1], [1, 0]], c = a sin q2 (-(2 qd1 + qd2) qd2, qd1^2), and J and
        the endpoint linear in the links' (cos, sin) of phi1 = q1, phi2 = q1 + q2."""
        b = q.shape[0]
        ang = np.empty((b, 3))
        ang[:, :2] = q
        ang[:, 2] = q[:, 0] + q[:, 1]
        cs, sn = np.cos(ang), np.sin(ang)
        m = (self._m_at_right_angle + (self._a2 * cs[:, 1])[:, None] * _COUPLING2).reshape(b, 2, 2)
        as2 = self._a2 * sn[:, 1]
        c = np.empty((b, 2))
        c[:, 0] = -as2 * (2.0 * qd[:, 0] + qd[:, 1]) * qd[:, 1]
        c[:, 1] = as2 * qd[:, 0] * qd[:, 0]
        trig = np.empty((b, 1, 4))
        trig[:, 0, 0], trig[:, 0, 1], trig[:, 0, 2], trig[:, 0, 3] = cs[:, 0], sn[:, 0], cs[:, 2], sn[:, 2]
        out = (trig @ self._trig2)[:, 0]
        jac = out[:, :4].reshape(b, 2, 2)
        return m, c, jac, out[:, 4:], (jac @ qd[:, :, None])[:, :, 0]


_COUPLING2 = np.array([2.0, 1.0, 1.0, 0.0])  # M's cos q2 terms, row-major

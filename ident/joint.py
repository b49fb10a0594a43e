"""Endpoint stiffness in joint space, and its split into muscle groups and a reflex remainder.

At the recorded posture, R = J^T K J - sum_m F_m d2x_m/dq2 (Appendix II; the
geometric term for a held background force F). R's symmetric part is fitted
by non-negative single-joint shoulder, single-joint elbow and two-joint muscle
stiffnesses (``synthetic.fit_muscle_groups``, cvxpy + Clarabel); its
antisymmetric part, (R - R^T)/2, cannot come from muscles and is reported as
the heteronymous reflex estimate: with reflex gains G_p, it is (G_p - G_p^T)/2.
The symmetric part of the reflex gains is indistinguishable from muscle
stiffness and goes into the muscle groups (the paper's point: zero curl does
not rule out feedback with equal gains).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocols.errors import DesignError
from synthetic.chain import PlanarChain
from synthetic.joint_space import endpoint_to_joint_stiffness
from synthetic.muscles import MuscleStiffness, fit_muscle_groups

__all__ = ["JointStiffness", "joint_stiffness", "posture_from_metadata"]


@dataclass(frozen=True)
class JointStiffness:
    """R (N m/rad) at posture q (rad), its muscle-group fit and the antisymmetric (reflex) remainder."""

    R: NDArray[np.float64]
    q: NDArray[np.float64]
    muscles: MuscleStiffness | None
    background_force: NDArray[np.float64] | None

    @property
    def R_sym(self) -> NDArray[np.float64]:
        return (self.R + self.R.T) / 2

    @property
    def reflex_antisymmetric(self) -> NDArray[np.float64]:
        """(R - R^T)/2, N m/rad: the heteronymous reflex estimate."""
        return (self.R - self.R.T) / 2

    def to_dict(self) -> dict[str, Any]:
        m = self.muscles
        return {"R": self.R.tolist(), "q_deg": np.degrees(self.q).tolist(),
                "background_force": None if self.background_force is None else self.background_force.tolist(),
                "reflex_antisymmetric": float(self.reflex_antisymmetric[0, 1]),
                "muscles": None if m is None else {"rs": m.rs, "re": m.re, "rt": m.rt, "residual": m.residual,
                                                   "feasible": m.feasible}}

    def summary(self) -> str:
        r = self.R
        lines = [f"Joint stiffness R (N m/rad) at q = ({', '.join(f'{v:.1f}' for v in np.degrees(self.q))}) deg",
                 f"  [[{r[0, 0]:8.3f}, {r[0, 1]:8.3f}], [{r[1, 0]:8.3f}, {r[1, 1]:8.3f}]]"]
        if self.muscles is not None:
            m = self.muscles
            lines.append(f"  muscles: shoulder rs = {m.rs:.3f}, elbow re = {m.re:.3f}, two-joint rt = {m.rt:.3f} N m/rad "
                         f"({'exact' if m.feasible else f'closest non-negative, residual {m.residual:.3g}'})")
        lines.append(f"  antisymmetric remainder (heteronymous reflex) = {self.reflex_antisymmetric[0, 1]:.3f} N m/rad")
        return "\n".join(lines)


def posture_from_metadata(metadata: dict) -> tuple[PlanarChain, NDArray[np.float64]] | None:
    """(chain of the recorded link lengths, q in rad) from a recording's metadata, if it has them."""
    lengths = metadata.get("link_lengths_m")
    q = (metadata.get("posture") or {}).get("q_deg") if isinstance(metadata.get("posture"), dict) else None
    if lengths is None or q is None or len(lengths) != len(q):
        return None
    return PlanarChain.uniform_rods(lengths), np.radians(np.asarray(q, dtype=float))


def joint_stiffness(K: ArrayLike, q: ArrayLike, chain: PlanarChain, *, force: ArrayLike | None = None) -> JointStiffness:
    """Joint stiffness of an endpoint K (N/m) at posture q (rad), split into muscles and reflex remainder."""
    q = np.asarray(q, dtype=float)
    if q.shape != (chain.n_links,):
        raise DesignError(f"posture must have {chain.n_links} joint angles, but got {q.shape}")
    R = endpoint_to_joint_stiffness(K, q, chain, force=force)
    muscles = fit_muscle_groups((R + R.T) / 2) if chain.n_links == 2 else None
    return JointStiffness(R=R, q=q, muscles=muscles,
                          background_force=None if force is None else np.asarray(force, dtype=float))

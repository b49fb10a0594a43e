"""Muscle stiffness that realises an end-point stiffness (Appendix II, Fig. 3).

Muscles act with equal, constant moment arms: single-joint shoulder muscles
give R = [[rs, 0], [0, 0]], single-joint elbow [[0, 0], [0, re]], and two-joint
muscles [[rt, rt], [rt, rt]] (eq. A26). Muscle stiffness is non-negative, so
an end-point stiffness K is realisable at posture q only if R = J^T K J
(eq. A24) lies in that cone. `solve_muscle_stiffness` finds the closest
non-negative (rs, re, rt) by least squares in cvxpy, solved by Clarabel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocols.errors import SubjectError

from .chain import PlanarChain
from .joint_space import endpoint_to_joint_stiffness

__all__ = ["MuscleStiffness", "solve_muscle_stiffness", "fit_muscle_groups", "muscle_joint_stiffness"]

#: Relative residual (||R(rs, re, rt) - R_target||_F / ||R_target||_F) below which the target is realised.
FEASIBILITY_TOL = 1e-6


def muscle_joint_stiffness(rs: float, re: float, rt: float) -> NDArray[np.float64]:
    """Joint stiffness of the three muscle groups, N m/rad (eq. A26)."""
    return np.array([[rs + rt, rt], [rt, re + rt]], dtype=float)


@dataclass(frozen=True)
class MuscleStiffness:
    """Non-negative muscle-group stiffnesses that best realise a joint stiffness.

    Attributes
    ----------
    rs, re, rt : float
        Single-joint shoulder, single-joint elbow and two-joint stiffness, N m/rad.
    R_target : ndarray (2, 2)
        The joint stiffness asked for, N m/rad.
    residual : float
        ||R(rs, re, rt) - R_target||_F, N m/rad.
    relative_residual : float
        residual / ||R_target||_F.
    feasible : bool
        relative_residual <= FEASIBILITY_TOL (1e-6).
    """

    rs: float
    re: float
    rt: float
    R_target: NDArray[np.float64]
    residual: float
    relative_residual: float
    feasible: bool

    @property
    def R(self) -> NDArray[np.float64]:
        """Joint stiffness of the solution, N m/rad."""
        return muscle_joint_stiffness(self.rs, self.re, self.rt)


def solve_muscle_stiffness(K_endpoint: ArrayLike, q: ArrayLike, chain: PlanarChain, two_joint: bool = True,
                           *, tol: float = FEASIBILITY_TOL) -> MuscleStiffness:
    """Non-negative muscle stiffnesses giving end-point stiffness `K_endpoint` (N/m) at posture `q` (rad).

    Parameters
    ----------
    K_endpoint : array_like (2, 2)
        Wanted end-point stiffness, N/m.
    q : array_like (2,)
        Relative joint angles, rad.
    chain : PlanarChain
        A two-link chain.
    two_joint : bool
        Whether two-joint muscles are available (default True); without them rt = 0.

    Examples
    --------
    >>> import numpy as np
    >>> arm = PlanarChain.uniform_rods([0.3, 0.3])
    >>> solve_muscle_stiffness(np.eye(2) * 300, np.radians([30, 120]), arm).feasible
    True
    >>> solve_muscle_stiffness(np.eye(2) * 300, np.radians([30, 60]), arm).feasible
    False
    """
    if chain.n_links != 2:
        raise SubjectError(f"the muscle model of Fig. 3 is for two links, but the chain has {chain.n_links}")
    return fit_muscle_groups(endpoint_to_joint_stiffness(K_endpoint, q, chain), two_joint=two_joint, tol=tol)


def fit_muscle_groups(R_target: ArrayLike, two_joint: bool = True, *, tol: float = FEASIBILITY_TOL) -> MuscleStiffness:
    """Closest non-negative (rs, re, rt) to a 2x2 joint stiffness (N m/rad), least squares in cvxpy + Clarabel.

    Only the symmetric part of `R_target` can be matched: muscles are springs.
    """
    target = np.asarray(R_target, dtype=float)
    if target.shape != (2, 2) or not np.all(np.isfinite(target)):
        raise SubjectError(f"the joint stiffness must be a finite 2x2 matrix, but got {R_target!r}")
    scale = float(np.linalg.norm(target))
    if scale == 0.0:
        return MuscleStiffness(0.0, 0.0, 0.0, target, 0.0, 0.0, True)
    r = cp.Variable(3, nonneg=True)
    rs, re, rt = r[0], r[1], r[2]
    model = cp.bmat([[rs + rt, rt], [rt, re + rt]])
    constraints = [] if two_joint else [rt == 0]
    problem = cp.Problem(cp.Minimize(cp.sum_squares(model - target / scale)), constraints)
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or r.value is None:
        raise SubjectError(f"muscle stiffness problem did not solve (status {problem.status})")
    vals = np.maximum(np.asarray(r.value, dtype=float), 0.0) * scale
    if not two_joint:
        vals[2] = 0.0
    resid = float(np.linalg.norm(muscle_joint_stiffness(*vals) - target))
    rel = resid / scale
    return MuscleStiffness(float(vals[0]), float(vals[1]), float(vals[2]), target, resid, rel, rel <= tol)

"""Joint-space and end-point stiffness (Appendix II, eqs. A20-A24).

With J = dx/dq, T = J^T F and R = -dT/dq:

    R = J^T K J - sum_m F_m d^2 x_m / dq^2

where F is the force the hand exerts (N). The second (geometric) term vanishes
at equilibrium, F = 0, which is the paper's eq. (A24); it is symmetric, so a
background force never creates curl. The inverse map uses compliances,
K = (J (R + G)^-1 J^T)^-1 with G the geometric term, which is J^-T (R + G) J^-1
for a two-link chain and the statically consistent end-point stiffness of a
redundant one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocols.errors import SubjectError

from .chain import PlanarChain

__all__ = ["endpoint_to_joint_stiffness", "joint_to_endpoint_stiffness", "geometric_stiffness"]


def _matrix(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n, n) or not np.all(np.isfinite(arr)):
        raise SubjectError(f"'{name}' must be a finite {n}x{n} matrix, but got shape {arr.shape}")
    return arr


def geometric_stiffness(q: ArrayLike, chain: PlanarChain, force: ArrayLike | None) -> NDArray[np.float64]:
    """G = sum_m F_m d^2 x_m / dq^2, shape (n, n), N m/rad; zeros when `force` is None."""
    n = chain.n_links
    if force is None:
        return np.zeros((n, n))
    f = np.asarray(force, dtype=float)
    if f.shape != (2,) or not np.all(np.isfinite(f)):
        raise SubjectError(f"'force' must be a finite 2-vector (N), but got {force!r}")
    return np.einsum("m,mjk->jk", f, chain.hessian(q))


def endpoint_to_joint_stiffness(K: ArrayLike, q: ArrayLike, chain: PlanarChain,
                                force: ArrayLike | None = None) -> NDArray[np.float64]:
    """Joint stiffness R (N m/rad) from end-point stiffness K (N/m) at posture q (rad).

    `force` is the background force the hand exerts on the handle, N (None: equilibrium).
    """
    K = _matrix("K", K, 2)
    j = chain.jacobian(q)
    return j.T @ K @ j - geometric_stiffness(q, chain, force)


def joint_to_endpoint_stiffness(R: ArrayLike, q: ArrayLike, chain: PlanarChain,
                                force: ArrayLike | None = None) -> NDArray[np.float64]:
    """End-point stiffness K (N/m) from joint stiffness R (N m/rad) at posture q (rad).

    Raises
    ------
    SubjectError
        At a singular posture (J loses rank) or if R + G is singular.
    """
    R = _matrix("R", R, chain.n_links)
    j = chain.jacobian(q)
    s = np.linalg.svd(j, compute_uv=False)
    if s[-1] <= 1e-9 * max(s[0], 1e-300):
        raise SubjectError(f"posture q = {np.degrees(np.asarray(q, float)).round(3).tolist()} deg is singular: "
                           "the end-point stiffness is not defined there")
    effective = R + geometric_stiffness(q, chain, force)
    if chain.n_links == 2:
        jinv = np.linalg.inv(j)
        return jinv.T @ effective @ jinv
    try:
        compliance = j @ np.linalg.solve(effective, j.T)
        return np.linalg.inv(compliance)
    except np.linalg.LinAlgError:
        raise SubjectError("joint stiffness (with the geometric term) is singular; no end-point stiffness") from None

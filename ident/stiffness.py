"""The stiffness value object and its decomposition (Hogan 1985, eqs. 4-6, 18, A6), in 1, 2 or 3 dimensions.

Sign: K = -dF/dx, so F = -K dx (the paper writes the matrix of -K entries).
Ks = (K + K^T)/2 is the spring-like part and Ka = (K - K^T)/2 the curl part;
``antisym_ratio`` = ||Ka||_F / ||Ks||_F in every dimension.

- d = 1 (a joint, N m/rad): K is a number; there is no curl and no ellipse.
- d = 2 (the plane): ``ka`` = (Kxy - Kyx)/2 is Ka's free entry and ``curl`` =
  Kyx - Kxy = dFx/dy - dFy/dx (eq. A6) is the curl of the force field. The
  ellipse is that of Mussa-Ivaldi et al. (1985): the image of the unit circle
  under Ks, with eigenvalues l1 >= l2: size = pi l1 l2, shape = l1/l2,
  orientation = angle of the eigenvector of l1 from +x in (-90, 90] degrees.
- d = 3 (space): ``curl`` is Ka's axial vector, the curl of F = -K dx:
  [K32 - K23, K13 - K31, K21 - K12]; the ellipsoid is Ks's principal
  stiffnesses l1 >= l2 >= l3 and their axes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocols.errors import SpringlikeError, plain

__all__ = ["Stiffness", "Ellipse", "Ellipsoid", "orientation_deg", "curl_of", "CURL_CONTRASTS"]


def curl_of(K: NDArray) -> float | NDArray[np.float64] | None:
    """The curl of F = -K dx: None (d = 1), Kyx - Kxy (d = 2), [K32 - K23, K13 - K31, K21 - K12] (d = 3)."""
    K = np.asarray(K, dtype=float)
    if K.shape == (2, 2):
        return float(K[1, 0] - K[0, 1])
    if K.shape == (3, 3):
        return np.array([K[2, 1] - K[1, 2], K[0, 2] - K[2, 0], K[1, 0] - K[0, 1]])
    return None


def _curl_contrasts(d: int) -> NDArray[np.float64]:
    """Rows c with c @ vec K (row-major) = each curl component; (0, 1) for d = 1."""
    if d == 1:
        return np.zeros((0, 1))
    e = np.eye(d)
    pairs = [(1, 0, 0, 1)] if d == 2 else [(2, 1, 1, 2), (0, 2, 2, 0), (1, 0, 0, 1)]  # (+ row, col, - row, col)
    return np.array([np.kron(e[a], e[b]) - np.kron(e[c], e[f]) for a, b, c, f in pairs])


#: The curl's contrasts on vec K (row-major) for each number of degrees of freedom.
CURL_CONTRASTS = {d: _curl_contrasts(d) for d in (1, 2, 3)}


def orientation_deg(vector: ArrayLike) -> float:
    """Angle of an axis (a direction without sense) from +x, degrees, in (-90, 90]."""
    v = np.asarray(vector, dtype=float)
    angle = float(np.degrees(np.arctan2(v[1], v[0])))
    while angle <= -90.0:
        angle += 180.0
    while angle > 90.0:
        angle -= 180.0
    return angle


@dataclass(frozen=True)
class Ellipse:
    """Stiffness ellipse: size (pi l1 l2, (N/m)^2), shape (l1/l2), orientation_deg (of l1's axis)."""

    size: float
    shape: float
    orientation_deg: float

    def to_dict(self) -> dict[str, float]:
        return {"size": self.size, "shape": self.shape, "orientation_deg": self.orientation_deg}


@dataclass(frozen=True)
class Ellipsoid:
    """Stiffness ellipsoid (d = 3): the principal stiffnesses l1 >= l2 >= l3 of Ks (N/m) and their unit axes
    (columns of `axes`, each with its largest component positive)."""

    principal: tuple[float, float, float]
    axes: tuple[tuple[float, float, float], ...]

    def to_dict(self) -> dict:
        return {"principal_stiffnesses": list(self.principal), "axes": [list(a) for a in np.asarray(self.axes).T]}


@dataclass(frozen=True, eq=False)
class Stiffness:
    """A d x d stiffness K (d = 1, 2, 3; N/m, or N m/rad for a joint), with its decomposition.

    Examples
    --------
    Fig. 2B of Hogan (1985): F = [[-5/2, 3/2], [3/2, -5/2]] dx, so K is minus that.

    >>> k = Stiffness([[2.5, -1.5], [-1.5, 2.5]])
    >>> k.eigenvalues.round(12).tolist(), k.curl
    ([4.0, 1.0], 0.0)
    """

    K: NDArray[np.float64]

    def __post_init__(self) -> None:
        try:
            k = np.array(self.K, dtype=float)
        except (TypeError, ValueError):
            raise SpringlikeError(f"K must be a square matrix of numbers, but got {plain(self.K)}") from None
        if k.ndim == 0:
            k = k.reshape(1, 1)
        if k.ndim != 2 or k.shape[0] != k.shape[1] or k.shape[0] not in (1, 2, 3) or not np.all(np.isfinite(k)):
            raise SpringlikeError(f"K must be a finite 1x1, 2x2 or 3x3 matrix, but got {plain(self.K)}")
        k.setflags(write=False)
        object.__setattr__(self, "K", k)

    @property
    def dof(self) -> int:
        """Degrees of freedom d (K is d x d)."""
        return int(self.K.shape[0])

    @cached_property
    def Ks(self) -> NDArray[np.float64]:
        """Symmetric (spring-like) part (K + K^T)/2, N/m."""
        return (self.K + self.K.T) / 2.0

    @cached_property
    def Ka(self) -> NDArray[np.float64]:
        """Antisymmetric (curl) part (K - K^T)/2, N/m."""
        return (self.K - self.K.T) / 2.0

    @property
    def ka(self) -> float | None:
        """Ka's free entry (Kxy - Kyx)/2, N/m (d = 2; None otherwise)."""
        return float((self.K[0, 1] - self.K[1, 0]) / 2.0) if self.dof == 2 else None

    @property
    def curl(self):
        """Curl of the field F = -K dx: Kyx - Kxy = dFx/dy - dFy/dx, N/m (eq. A6) for d = 2; the axial vector
        [K32 - K23, K13 - K31, K21 - K12] for d = 3; None for d = 1."""
        return curl_of(self.K)

    @property
    def antisym_ratio(self) -> float:
        """||Ka||_F / ||Ks||_F (inf when Ks = 0 and Ka != 0)."""
        num, den = np.linalg.norm(self.Ka), np.linalg.norm(self.Ks)
        return float(num / den) if den > 0 else (0.0 if num == 0 else float("inf"))

    @property
    def k_ratio(self) -> float | None:
        """sqrt|det Ka| / sqrt|det Ks| (d = 2; None otherwise: det Ka is 0 for d = 1 and 3)."""
        if self.dof != 2:
            return None
        num, den = np.sqrt(abs(np.linalg.det(self.Ka))), np.sqrt(abs(np.linalg.det(self.Ks)))
        return float(num / den) if den > 0 else (0.0 if num == 0 else float("inf"))

    @property
    def definite(self) -> bool:
        """Whether Ks is positive definite (a stable, spring-like posture); else it has no ellipse."""
        return bool(self._eig[0][-1] > 0)

    @cached_property
    def _eig(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        w, v = np.linalg.eigh(self.Ks)
        order = np.argsort(w)[::-1]
        return w[order], v[:, order]

    @property
    def eigenvalues(self) -> NDArray[np.float64]:
        """Eigenvalues of Ks, descending, N/m."""
        return self._eig[0].copy()

    @property
    def eigenvectors(self) -> NDArray[np.float64]:
        """Unit eigenvectors of Ks as columns, in the order of `eigenvalues`."""
        return self._eig[1].copy()

    @cached_property
    def ellipse(self) -> Ellipse | None:
        """Size, shape and orientation of the stiffness ellipse (d = 2; None otherwise)."""
        if self.dof != 2:
            return None
        l1, l2 = self._eig[0]
        shape = float(l1 / l2) if l2 != 0 else float("inf")
        return Ellipse(size=float(np.pi * l1 * l2), shape=shape, orientation_deg=orientation_deg(self._eig[1][:, 0]))

    @cached_property
    def ellipsoid(self) -> Ellipsoid | None:
        """Principal stiffnesses and axes of Ks (d = 3; None otherwise)."""
        if self.dof != 3:
            return None
        vecs = self._eig[1].copy()
        signs = np.sign(vecs[np.abs(vecs).argmax(axis=0), np.arange(3)])
        vecs = vecs * np.where(signs == 0, 1.0, signs)
        return Ellipsoid(principal=tuple(float(v) for v in self._eig[0]),
                         axes=tuple(tuple(float(x) for x in row) for row in vecs))

    def force(self, dx: ArrayLike) -> NDArray[np.float64]:
        """Force of the field at displacement(s) dx (m, shape (d,) or (n, d)): -K dx, N."""
        dx = np.asarray(dx, dtype=float)
        return -(dx @ self.K.T)

    def potential(self, dx: ArrayLike) -> NDArray[np.float64] | float:
        """Potential energy 1/2 dx^T K dx of the spring-like part, J (eq. 18)."""
        dx = np.asarray(dx, dtype=float)
        e = 0.5 * np.einsum("...i,ij,...j->...", dx, self.Ks, dx)
        return float(e) if e.ndim == 0 else e

    def __repr__(self) -> str:
        return f"Stiffness(K={self.K.tolist()!r})"

"""The endpoint stiffness value object and its decomposition (Hogan 1985, eqs. 4-6, 18, A6).

Sign: K = -dF/dx, so F = -K dx (the paper writes the matrix of -K entries).
Ks = (K + K^T)/2 is the spring-like part and Ka = (K - K^T)/2 the curl part;
``ka`` = (Kxy - Kyx)/2 is Ka's free entry and ``curl`` = Kyx - Kxy =
dFx/dy - dFy/dx (eq. A6) is the curl of the force field. The ellipse is that of
Mussa-Ivaldi et al. (1985): the image of the unit circle under Ks, with
eigenvalues l1 >= l2: size = pi l1 l2, shape = l1/l2, orientation = angle of
the eigenvector of l1 from +x in (-90, 90] degrees.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocols.errors import SpringlikeError, plain

__all__ = ["Stiffness", "Ellipse", "orientation_deg"]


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


@dataclass(frozen=True, eq=False)
class Stiffness:
    """A 2x2 endpoint stiffness K, N/m, with its decomposition.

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
            raise SpringlikeError(f"K must be a 2x2 matrix of numbers, but got {plain(self.K)}") from None
        if k.shape != (2, 2) or not np.all(np.isfinite(k)):
            raise SpringlikeError(f"K must be a finite 2x2 matrix (N/m), but got {plain(self.K)}")
        k.setflags(write=False)
        object.__setattr__(self, "K", k)

    @cached_property
    def Ks(self) -> NDArray[np.float64]:
        """Symmetric (spring-like) part (K + K^T)/2, N/m."""
        return (self.K + self.K.T) / 2.0

    @cached_property
    def Ka(self) -> NDArray[np.float64]:
        """Antisymmetric (curl) part (K - K^T)/2, N/m."""
        return (self.K - self.K.T) / 2.0

    @property
    def ka(self) -> float:
        """Ka's free entry (Kxy - Kyx)/2, N/m."""
        return float((self.K[0, 1] - self.K[1, 0]) / 2.0)

    @property
    def curl(self) -> float:
        """Curl of the field F = -K dx: Kyx - Kxy = dFx/dy - dFy/dx, N/m (eq. A6)."""
        return float(self.K[1, 0] - self.K[0, 1])

    @property
    def antisym_ratio(self) -> float:
        """||Ka||_F / ||Ks||_F (inf when Ks = 0 and Ka != 0)."""
        num, den = np.linalg.norm(self.Ka), np.linalg.norm(self.Ks)
        return float(num / den) if den > 0 else (0.0 if num == 0 else float("inf"))

    @property
    def k_ratio(self) -> float:
        """sqrt|det Ka| / sqrt|det Ks|."""
        num, den = np.sqrt(abs(np.linalg.det(self.Ka))), np.sqrt(abs(np.linalg.det(self.Ks)))
        return float(num / den) if den > 0 else (0.0 if num == 0 else float("inf"))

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
    def ellipse(self) -> Ellipse:
        """Size, shape and orientation of the stiffness ellipse."""
        l1, l2 = self._eig[0]
        shape = float(l1 / l2) if l2 != 0 else float("inf")
        return Ellipse(size=float(np.pi * l1 * l2), shape=shape, orientation_deg=orientation_deg(self._eig[1][:, 0]))

    def force(self, dx: ArrayLike) -> NDArray[np.float64]:
        """Force of the field at displacement(s) dx (m, shape (2,) or (n, 2)): -K dx, N."""
        dx = np.asarray(dx, dtype=float)
        return -(dx @ self.K.T)

    def potential(self, dx: ArrayLike) -> NDArray[np.float64] | float:
        """Potential energy 1/2 dx^T K dx of the spring-like part, J (eq. 18)."""
        dx = np.asarray(dx, dtype=float)
        e = 0.5 * np.einsum("...i,ij,...j->...", dx, self.Ks, dx)
        return float(e) if e.ndim == 0 else e

    def __repr__(self) -> str:
        return f"Stiffness(K={self.K.tolist()!r})"

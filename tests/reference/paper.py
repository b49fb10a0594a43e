"""Reference numbers from Hogan (1985), "The mechanics of multi-joint posture and
movement control", Biol. Cybern. 52:315-331 (text in shared/reference/).

Each constant names where it comes from. The paper writes force = (matrix) dx,
i.e. the matrix of -K entries; springlike's K is its negative.
"""

import numpy as np

#: Fig. 2A caption: anti-symmetric field [Fx, Fy] = [[0, -1], [1, 0]] [dx, dy].
FIG2A_FORCE_MATRIX = np.array([[0.0, -1.0], [1.0, 0.0]])

#: Fig. 2B caption: symmetric field [Fx, Fy] = [[-5/2, 3/2], [3/2, -5/2]] [dx, dy].
FIG2B_FORCE_MATRIX = np.array([[-2.5, 1.5], [1.5, -2.5]])

#: Fig. 2 caption: "For this stiffness the eigenvalues are 1 and 4 respectively".
FIG2B_EIGENVALUES = (4.0, 1.0)

#: Table 1: apparent end-point mass (kg) of a three-segment chain of uniform rods,
#: 1 kg/m, against the distal link's orientation (deg): (x-direction, y-direction).
#: Configuration per DESIGN.md: lengths 3, 2, 1 m from the shoulder, end-point at
#: (0, 3 sqrt 2) m, shoulder at the origin.
TABLE1 = {90.0: (0.322, 1.823), 135.0: (0.568, 0.568), 180.0: (1.823, 0.322)}
TABLE1_LENGTHS = (3.0, 2.0, 1.0)
TABLE1_ENDPOINT = (0.0, 3.0 * np.sqrt(2.0))
#: The table gives three decimals; the issue asks for agreement within 0.002 kg.
TABLE1_TOL_KG = 0.002

#: Appendix II, eq. (A30): with l1 = l2 and non-negative Rs, Re, Rt an isotropic
#: end-point stiffness is achievable for 90 < theta2 < 180 deg; with Rt = 0 (no
#: two-joint muscles) nowhere (text after eq. A29; Fig. 3 caption).
APPENDIX2_FEASIBLE_THETA2_DEG = (90.0, 180.0)


def appendix2_muscles(K: float, l1: float, l2: float, theta2: float) -> tuple[float, float, float]:
    """Eqs. (A27)-(A29): Rs, Re, Rt for an isotropic end-point stiffness K (theta2 in rad)."""
    c2 = np.cos(theta2)
    return K * (l1**2 + l1 * l2 * c2), -K * l1 * l2 * c2, K * (l2**2 + l1 * l2 * c2)


def eq_a25(K: float, l1: float, l2: float, theta2: float) -> np.ndarray:
    """Eq. (A25): joint stiffness of an isotropic end-point stiffness K."""
    c2 = np.cos(theta2)
    return K * np.array([[l1**2 + l2**2 + 2 * l1 * l2 * c2, l2**2 + l1 * l2 * c2], [l2**2 + l1 * l2 * c2, l2**2]])

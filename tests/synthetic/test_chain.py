import numpy as np
import pytest

from protocols import SubjectError
from synthetic import PlanarChain
from tests.reference.paper import TABLE1, TABLE1_ENDPOINT, TABLE1_LENGTHS, TABLE1_TOL_KG


def _table1_posture(hand_deg: float) -> np.ndarray:
    """Joint angles putting the hand's end-point at TABLE1_ENDPOINT with the hand at `hand_deg`."""
    l3 = TABLE1_LENGTHS[2]
    phi = np.radians(hand_deg)
    wrist = np.asarray(TABLE1_ENDPOINT) - l3 * np.array([np.cos(phi), np.sin(phi)])
    q12 = PlanarChain.uniform_rods(TABLE1_LENGTHS[:2]).inverse_kinematics(wrist, elbow=1)
    return np.r_[q12, phi - q12.sum()]


@pytest.mark.parametrize("hand_deg", sorted(TABLE1))
def test_table1_apparent_masses(hand_deg):
    """Hogan (1985) Table 1: apparent end-point mass of a 3-link chain of 1 kg/m rods."""
    chain = PlanarChain.uniform_rods(TABLE1_LENGTHS, density=1.0)
    q = _table1_posture(hand_deg)
    np.testing.assert_allclose(chain.endpoint(q), TABLE1_ENDPOINT, atol=1e-12)
    mx, my = TABLE1[hand_deg]
    assert chain.apparent_mass(q, [1.0, 0.0]) == pytest.approx(mx, abs=TABLE1_TOL_KG)
    assert chain.apparent_mass(q, np.pi / 2) == pytest.approx(my, abs=TABLE1_TOL_KG)


def test_jacobian_and_hessian_match_finite_differences(rng):
    chain = PlanarChain.uniform_rods([0.4, 0.3, 0.2, 0.1])
    q = rng.uniform(-2, 2, 4)
    eps = 1e-6
    eye = np.eye(4)
    jn = np.column_stack([(chain.endpoint(q + eps * e) - chain.endpoint(q - eps * e)) / (2 * eps) for e in eye])
    np.testing.assert_allclose(chain.jacobian(q), jn, atol=1e-8)
    hn = np.stack([(chain.jacobian(q + eps * e) - chain.jacobian(q - eps * e)) / (2 * eps) for e in eye], axis=-1)
    np.testing.assert_allclose(chain.hessian(q), hn, atol=1e-7)


def test_jacobian_is_eq_a19():
    chain = PlanarChain.uniform_rods([0.33, 0.34])
    q1, q2 = 0.7, 1.2
    l1, l2 = chain.lengths
    s1, s12, c1, c12 = np.sin(q1), np.sin(q1 + q2), np.cos(q1), np.cos(q1 + q2)
    expected = [[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]]
    np.testing.assert_allclose(chain.jacobian([q1, q2]), expected, atol=1e-15)


def test_two_link_mass_matrix_closed_form():
    """The textbook two-link inertia matrix (e.g. Shadmehr & Mussa-Ivaldi 1994)."""
    arm = PlanarChain.two_link_arm()
    m1, m2 = arm.masses
    i1, i2 = arm.inertias
    l1 = arm.lengths[0]
    r1, r2 = arm.com
    for q2 in (0.3, 1.5, 2.6):
        c2 = np.cos(q2)
        m11 = i1 + i2 + m1 * r1**2 + m2 * (l1**2 + r2**2 + 2 * l1 * r2 * c2)
        m12 = i2 + m2 * (r2**2 + l1 * r2 * c2)
        m22 = i2 + m2 * r2**2
        np.testing.assert_allclose(arm.mass_matrix([0.4, q2]), [[m11, m12], [m12, m22]], rtol=1e-12)


def test_kinetic_energy_matches_mass_matrix(rng):
    """1/2 qdot^T M qdot equals the sum of the links' translational and rotational energies."""
    chain = PlanarChain(lengths=[0.5, 0.4, 0.3], masses=[2.0, 1.5, 0.5], inertias=[0.05, 0.03, 0.01],
                        com=[0.2, 0.25, 0.1])
    q, qd = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    eps = 1e-7

    def coms(qq):
        phi = np.cumsum(qq)
        e = np.column_stack([np.cos(phi), np.sin(phi)])
        joints = np.vstack([[0, 0], np.cumsum(chain.lengths[:, None] * e, axis=0)])[:-1]
        return joints + chain.com[:, None] * e

    v = (coms(q + eps * qd) - coms(q - eps * qd)) / (2 * eps)
    w = np.cumsum(qd)
    energy = 0.5 * np.sum(chain.masses * np.sum(v**2, axis=1)) + 0.5 * np.sum(chain.inertias * w**2)
    assert 0.5 * qd @ chain.mass_matrix(q) @ qd == pytest.approx(energy, rel=1e-8)


def test_inverse_kinematics_round_trip():
    arm = PlanarChain.two_link_arm()
    for point in ([0.1, 0.45], [-0.2, 0.3], [0.3, 0.2]):
        for elbow in (1, -1):
            q = arm.inverse_kinematics(point, elbow=elbow)
            np.testing.assert_allclose(arm.endpoint(q), point, atol=1e-12)
            assert np.sign(q[1]) == elbow
    with pytest.raises(SubjectError, match="out of reach"):
        arm.inverse_kinematics([1.0, 1.0])


def test_mobility_is_symmetric_positive_definite():
    arm = PlanarChain.two_link_arm()
    w = arm.endpoint_mobility(np.radians([45, 90]))
    np.testing.assert_allclose(w, w.T, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(w) > 0)

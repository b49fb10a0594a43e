import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ident import Stiffness, orientation_deg
from protocols import SpringlikeError
from tests.reference.paper import FIG2A_FORCE_MATRIX, FIG2B_EIGENVALUES, FIG2B_FORCE_MATRIX

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
matrices = st.lists(finite, min_size=4, max_size=4).map(lambda v: np.array(v).reshape(2, 2))


def test_fig2b_eigenvalues_and_zero_curl():
    """Hogan (1985) Fig. 2B: eigenvalues 4 and 1, stiffness along the diagonals, no curl."""
    k = Stiffness(-FIG2B_FORCE_MATRIX)
    np.testing.assert_allclose(k.eigenvalues, FIG2B_EIGENVALUES, atol=1e-12)
    assert k.curl == 0.0 and k.ka == 0.0 and k.antisym_ratio == 0.0
    # the stiff axis (4) is the (1, -1) diagonal, the compliant one (1) the (1, 1) diagonal
    assert k.ellipse.orientation_deg == pytest.approx(-45.0)
    np.testing.assert_allclose(np.abs(k.eigenvectors[:, 1]), [np.sqrt(0.5)] * 2)
    assert k.ellipse.shape == pytest.approx(4.0)
    assert k.ellipse.size == pytest.approx(np.pi * 4.0)


def test_fig2a_pure_curl():
    """Fig. 2A: a purely antisymmetric field: Ks = 0, forces at right angles to displacements."""
    k = Stiffness(-FIG2A_FORCE_MATRIX)
    np.testing.assert_array_equal(k.Ks, np.zeros((2, 2)))
    # curl of F = [[0, -1], [1, 0]] dx is dFx/dy - dFy/dx = -1 - 1 = -2 (eq. A6)
    assert k.curl == -2.0
    assert k.ka == 1.0
    assert k.antisym_ratio == np.inf
    dx = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    f = k.force(dx)
    np.testing.assert_allclose(np.einsum("ij,ij->i", f, dx), 0.0, atol=1e-15)
    np.testing.assert_allclose(f, dx @ FIG2A_FORCE_MATRIX.T)


def test_definitions_on_a_general_matrix():
    K = np.array([[312.4, -58.9], [20.3, 180.2]])
    k = Stiffness(K)
    np.testing.assert_allclose(k.Ks, [[312.4, -19.3], [-19.3, 180.2]])
    np.testing.assert_allclose(k.Ka, [[0.0, -39.6], [39.6, 0.0]])
    assert k.ka == pytest.approx(-39.6)
    assert k.curl == pytest.approx(79.2)
    assert k.antisym_ratio == pytest.approx(np.sqrt(2) * 39.6 / np.linalg.norm(k.Ks))
    assert k.k_ratio == pytest.approx(39.6 / np.sqrt(np.linalg.det(k.Ks)))
    l1, l2 = k.eigenvalues
    assert l1 > l2
    np.testing.assert_allclose(k.Ks @ k.eigenvectors, k.eigenvectors * k.eigenvalues)
    dx = np.array([0.003, -0.002])
    assert k.potential(dx) == pytest.approx(0.5 * dx @ K @ dx)


def test_value_object_is_immutable_and_validated():
    k = Stiffness(np.eye(2))
    with pytest.raises(ValueError):
        k.K[0, 0] = 5.0
    with pytest.raises(SpringlikeError, match="1x1, 2x2 or 3x3"):
        Stiffness(np.eye(2, 3))
    with pytest.raises(SpringlikeError, match="1x1, 2x2 or 3x3"):
        Stiffness(np.eye(4))
    with pytest.raises(SpringlikeError, match="finite"):
        Stiffness([[1, np.nan], [0, 1]])


@given(matrices, st.floats(-np.pi, np.pi))
@settings(max_examples=200, deadline=None)
def test_curl_is_a_scalar_under_rotation(K, angle):
    """Rotating coordinates (K' = Q K Q^T) leaves the curl and the eigenvalues of Ks unchanged."""
    c, s = np.cos(angle), np.sin(angle)
    q = np.array([[c, -s], [s, c]])
    a, b = Stiffness(K), Stiffness(q @ K @ q.T)
    scale = 1.0 + np.abs(K).max()
    assert b.curl == pytest.approx(a.curl, abs=1e-9 * scale)
    np.testing.assert_allclose(b.eigenvalues, a.eigenvalues, atol=1e-9 * scale)


@given(matrices, finite)
@settings(max_examples=200, deadline=None)
def test_ks_is_invariant_to_the_split(K, extra):
    """Adding any antisymmetric matrix changes Ka (and the curl) but never Ks; K = Ks + Ka."""
    a = Stiffness(K)
    b = Stiffness(K + np.array([[0.0, extra], [-extra, 0.0]]))
    np.testing.assert_allclose(b.Ks, a.Ks, atol=1e-9)
    np.testing.assert_allclose(a.Ks + a.Ka, K, atol=1e-9)
    assert b.curl == pytest.approx(a.curl - 2 * extra, abs=1e-9 * (1 + abs(extra) + np.abs(K).max()))


@pytest.mark.parametrize("vec,expected", [((1, 0), 0.0), ((0, 1), 90.0), ((0, -1), 90.0), ((-1, 0), 0.0),
                                          ((1, 1), 45.0), ((-1, 1), -45.0), ((1, -1), -45.0)])
def test_orientation_range(vec, expected):
    assert orientation_deg(vec) == pytest.approx(expected)
    assert -90.0 < orientation_deg(vec) <= 90.0

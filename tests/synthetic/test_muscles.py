import numpy as np
import pytest

from protocols import SubjectError
from synthetic import PlanarChain, solve_muscle_stiffness
from tests.reference.paper import APPENDIX2_FEASIBLE_THETA2_DEG, appendix2_muscles

L = 0.32
CHAIN = PlanarChain.uniform_rods([L, L])  # l1 = l2, as Appendix II assumes
K_ISO = 400.0 * np.eye(2)
lo, hi = APPENDIX2_FEASIBLE_THETA2_DEG


@pytest.mark.parametrize("theta2", np.arange(lo + 2.5, hi, 7.5))
def test_isotropic_feasible_inside_region_a30(theta2):
    """Appendix II, eq. (A30): feasible for 90 < theta2 < 180 deg, with the values of eqs. (A27)-(A29)."""
    for theta1 in (0.0, 45.0, 90.0):
        sol = solve_muscle_stiffness(K_ISO, np.radians([theta1, theta2]), CHAIN)
        assert sol.feasible, (theta1, theta2, sol.relative_residual)
        rs, re, rt = appendix2_muscles(400.0, L, L, np.radians(theta2))
        np.testing.assert_allclose([sol.rs, sol.re, sol.rt], [rs, re, rt], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("theta2", np.arange(5.0, lo - 1.0, 7.5))
def test_isotropic_infeasible_below_90(theta2):
    sol = solve_muscle_stiffness(K_ISO, np.radians([30.0, theta2]), CHAIN)
    assert not sol.feasible
    assert min(sol.rs, sol.re, sol.rt) >= 0.0


@pytest.mark.parametrize("theta2", np.arange(5.0, 180.0, 7.5))
def test_without_two_joint_muscles_nowhere(theta2):
    sol = solve_muscle_stiffness(K_ISO, np.radians([30.0, theta2]), CHAIN, two_joint=False)
    assert not sol.feasible
    assert sol.rt == 0.0


def test_solution_reproduces_a_realisable_stiffness():
    arm = PlanarChain.two_link_arm()
    q = np.radians([40.0, 100.0])
    R = np.array([[15.0 + 6.0, 6.0], [6.0, 10.0 + 6.0]])  # rs = 15, re = 10, rt = 6
    from synthetic import joint_to_endpoint_stiffness

    sol = solve_muscle_stiffness(joint_to_endpoint_stiffness(R, q, arm), q, arm)
    assert sol.feasible
    np.testing.assert_allclose([sol.rs, sol.re, sol.rt], [15.0, 10.0, 6.0], rtol=1e-6)


def test_needs_two_links():
    with pytest.raises(SubjectError, match="two links"):
        solve_muscle_stiffness(K_ISO, [0.1, 0.2, 0.3], PlanarChain.uniform_rods([1, 1, 1]))

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from synthetic import PlanarChain, endpoint_to_joint_stiffness, geometric_stiffness, joint_to_endpoint_stiffness
from tests.reference.paper import eq_a25

ARM = PlanarChain.two_link_arm()
entries = st.floats(-500, 500, allow_nan=False)


@given(st.lists(entries, min_size=4, max_size=4), st.floats(0.1, 1.4), st.floats(0.3, 2.8),
       st.lists(st.floats(-20, 20), min_size=2, max_size=2))
@settings(max_examples=150, deadline=None)
def test_round_trip_endpoint_joint_endpoint(k, q1, q2, force):
    K = np.array(k).reshape(2, 2)
    q = np.array([q1, q2])
    R = endpoint_to_joint_stiffness(K, q, ARM, force=force)
    back = joint_to_endpoint_stiffness(R, q, ARM, force=force)
    np.testing.assert_allclose(back, K, atol=1e-7 * (1 + np.abs(K).max()))


def test_isotropic_stiffness_is_eq_a25():
    """Appendix II, eq. (A25)."""
    chain = PlanarChain.uniform_rods([0.3, 0.35])
    for q2 in (0.5, 1.6, 2.5):
        R = endpoint_to_joint_stiffness(300 * np.eye(2), [0.8, q2], chain)
        np.testing.assert_allclose(R, eq_a25(300, 0.3, 0.35, q2), rtol=1e-12)


def test_geometric_term_is_minus_dT_dq(rng):
    """R = -dT/dq for T = J^T F(x(q)) with F = F0 - K (x - x0): the background force adds -sum F_m d2x_m."""
    chain = PlanarChain.uniform_rods([0.4, 0.3, 0.2])
    q0 = np.array([0.5, 0.9, -0.4])
    x0 = chain.endpoint(q0)
    K = np.array([[400.0, 30.0], [-50.0, 250.0]])
    F0 = np.array([4.0, -7.0])

    def torque(q):
        return chain.jacobian(q).T @ (F0 - K @ (chain.endpoint(q) - x0))

    eps = 1e-6
    numeric = -np.column_stack([(torque(q0 + eps * e) - torque(q0 - eps * e)) / (2 * eps) for e in np.eye(3)])
    np.testing.assert_allclose(endpoint_to_joint_stiffness(K, q0, chain, force=F0), numeric, atol=1e-6)
    g = geometric_stiffness(q0, chain, F0)
    np.testing.assert_allclose(g, g.T, atol=1e-14)  # symmetric: a background force adds no curl


def test_redundant_chain_endpoint_stiffness_is_the_static_one():
    """For 3 links, K from joint springs equals the end-point force per displacement at static equilibrium."""
    chain = PlanarChain.uniform_rods([0.3, 0.3, 0.15])
    q = np.array([0.4, 1.2, 0.5])
    R = np.diag([30.0, 20.0, 5.0]) + 2.0
    K = joint_to_endpoint_stiffness(R, q, chain)
    j = chain.jacobian(q)
    # displace the end-point by dx; joints minimise 1/2 dq^T R dq subject to J dq = dx
    dx = np.array([1e-4, -2e-4])
    rinv = np.linalg.inv(R)
    dq = rinv @ j.T @ np.linalg.solve(j @ rinv @ j.T, dx)
    force = -np.linalg.pinv(j.T) @ (R @ dq)  # the end-point force that balances the joint torques
    np.testing.assert_allclose(force, -K @ dx, rtol=1e-9)
    assert K == pytest.approx(K.T)

import numpy as np
import pytest

from ident import fit_static, joint_stiffness, posture_from_metadata
from protocols import ramp_and_hold
from synthetic import ArmSubject, Reflex, simulate


def test_joint_stiffness_of_the_true_k_is_the_arms_r():
    arm = ArmSubject(reflex=Reflex(position_gain=[[0.0, 4.0], [1.0, 0.0]]))
    js = joint_stiffness(arm.endpoint_stiffness(), arm.q0, arm.chain)
    np.testing.assert_allclose(js.R, arm.joint_stiffness(), atol=1e-9)
    # antisymmetric remainder = (G_p - G_p^T)/2, the heteronymous reflex estimate
    assert js.reflex_antisymmetric[0, 1] == pytest.approx((4.0 - 1.0) / 2)
    # muscles: intrinsic (9, 10, 6) plus the symmetric part of the reflex, (0, 2.5; 2.5, 0)
    m = js.muscles
    assert m.feasible
    np.testing.assert_allclose([m.rs, m.re, m.rt], [9.0 - 2.5, 10.0 - 2.5, 6.0 + 2.5], atol=1e-6)


def test_background_force_adds_the_geometric_term():
    arm = ArmSubject()
    F = np.array([3.0, -5.0])
    js = joint_stiffness(arm.endpoint_stiffness(), arm.q0, arm.chain, force=F)
    geometric = np.einsum("m,mjk->jk", F, arm.chain.hessian(arm.q0))
    np.testing.assert_allclose(js.R, arm.joint_stiffness() - geometric, atol=1e-9)
    assert np.allclose(js.R - js.R.T, arm.joint_stiffness() - arm.joint_stiffness().T)  # no curl from F


def test_from_a_simulated_recording():
    arm = ArmSubject(reflex=Reflex(position_gain=[[0.0, 3.0], [0.0, 0.0]]))
    rec = simulate([arm], ramp_and_hold(repetitions=1, seed=2), seeds=[3])[0]
    chain, q = posture_from_metadata(rec.metadata)
    js = joint_stiffness(fit_static(rec).K, q, chain)
    assert js.reflex_antisymmetric[0, 1] == pytest.approx(1.5, abs=0.3)

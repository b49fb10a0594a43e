"""springlike.synthetic: limb mechanics, muscles, synthetic subjects and their simulation.

Uses protocols only.
"""

from .chain import TWO_LINK_ARM, PlanarChain
from .joint_space import endpoint_to_joint_stiffness, geometric_stiffness, joint_to_endpoint_stiffness
from .linear import DEFAULT_JOINT_STIFFNESS, DEFAULT_JOINT_VISCOSITY, LinearSubject, Noise
from .muscles import FEASIBILITY_TOL, MuscleStiffness, muscle_joint_stiffness, solve_muscle_stiffness
from .subjects import SUBJECT_TYPES, load_subject, subject_from_dict

__all__ = [
    "PlanarChain", "TWO_LINK_ARM",
    "endpoint_to_joint_stiffness", "joint_to_endpoint_stiffness", "geometric_stiffness",
    "solve_muscle_stiffness", "MuscleStiffness", "muscle_joint_stiffness", "FEASIBILITY_TOL",
    "LinearSubject", "Noise", "DEFAULT_JOINT_STIFFNESS", "DEFAULT_JOINT_VISCOSITY",
    "load_subject", "subject_from_dict", "SUBJECT_TYPES",
]

"""springlike.synthetic: limb mechanics, muscles, synthetic subjects and their simulation.

Uses protocols only.
"""

from .chain import TWO_LINK_ARM, PlanarChain
from .joint_space import endpoint_to_joint_stiffness, geometric_stiffness, joint_to_endpoint_stiffness
from .linear import DEFAULT_JOINT_STIFFNESS, DEFAULT_JOINT_VISCOSITY, LinearSubject, Noise
from .muscles import FEASIBILITY_TOL, MuscleStiffness, fit_muscle_groups, muscle_joint_stiffness, solve_muscle_stiffness
from .ankle import ANKLE_DEFAULTS, AnkleSubject
from .arm import DEFAULT_GROUPS, ArmNoise, ArmSubject, Movement, Muscles, Reflex, Robot
from .batch import BatchChain
from .population import SPREAD_KEYS, draw_population
from .simulator import DEFAULT_DT, rk4_step, simulate
from .subjects import SUBJECT_TYPES, Subject, load_subject, subject_from_dict

__all__ = [
    "PlanarChain", "TWO_LINK_ARM",
    "endpoint_to_joint_stiffness", "joint_to_endpoint_stiffness", "geometric_stiffness",
    "solve_muscle_stiffness", "fit_muscle_groups", "MuscleStiffness", "muscle_joint_stiffness", "FEASIBILITY_TOL",
    "LinearSubject", "Noise", "DEFAULT_JOINT_STIFFNESS", "DEFAULT_JOINT_VISCOSITY", "AnkleSubject", "ANKLE_DEFAULTS",
    "Subject", "load_subject", "subject_from_dict", "SUBJECT_TYPES",
    "ArmSubject", "Muscles", "Reflex", "Robot", "ArmNoise", "Movement", "DEFAULT_GROUPS",
    "BatchChain", "simulate", "rk4_step", "DEFAULT_DT", "draw_population", "SPREAD_KEYS",
]

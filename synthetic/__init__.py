"""springlike.synthetic: limb mechanics, muscles, synthetic subjects and their simulation.

Uses protocols only.

Public names load their module on first use (`protocols.lazy`).
"""

from protocols.lazy import lazy_exports

_EXPORTS = {
    "PlanarChain": ".chain",
    "TWO_LINK_ARM": ".chain",
    "endpoint_to_joint_stiffness": ".joint_space",
    "joint_to_endpoint_stiffness": ".joint_space",
    "geometric_stiffness": ".joint_space",
    "solve_muscle_stiffness": ".muscles",
    "fit_muscle_groups": ".muscles",
    "MuscleStiffness": ".muscles",
    "muscle_joint_stiffness": ".muscles",
    "FEASIBILITY_TOL": ".muscles",
    "LinearSubject": ".linear",
    "Noise": ".linear",
    "DEFAULT_JOINT_STIFFNESS": ".linear",
    "DEFAULT_JOINT_VISCOSITY": ".linear",
    "AnkleSubject": ".ankle",
    "ANKLE_DEFAULTS": ".ankle",
    "Subject": ".subjects",
    "load_subject": ".subjects",
    "subject_from_dict": ".subjects",
    "SUBJECT_TYPES": ".subjects",
    "ArmSubject": ".arm",
    "Muscles": ".arm",
    "Reflex": ".arm",
    "Robot": ".arm",
    "ArmNoise": ".arm",
    "Movement": ".arm",
    "DEFAULT_GROUPS": ".arm",
    "BatchChain": ".batch",
    "simulate": ".simulator",
    "rk4_step": ".simulator",
    "DEFAULT_DT": ".simulator",
    "draw_population": ".population",
    "SPREAD_KEYS": ".population",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

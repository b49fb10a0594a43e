"""Seeded populations of arm subjects.

A spread file (JSON) names a base subject and how its parameters vary::

    {"subject": {"type": "arm", ...},          # default: DESIGN.md's arm
     "cv": {"muscle_stiffness": 0.3,           # lognormal, per muscle group
            "muscle_viscosity": 0.3,
            "reflex": 0.0,                     # scales both gain matrices
            "lengths": 0.05,                   # per link; com scales with it
            "masses": 0.1},                    # per link; inertia scales with m l^2
     "posture_sd_deg": [5.0, 5.0]}             # Gaussian, per joint

A lognormal factor with coefficient of variation cv is exp(s z - s^2/2) with
s^2 = log(1 + cv^2) and z standard normal: mean 1, always positive. Missing
keys mean no variation.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from protocols.errors import SubjectError

from .arm import ArmSubject, Muscles, Reflex
from .chain import PlanarChain

__all__ = ["draw_population", "SPREAD_KEYS"]

SPREAD_KEYS = ("muscle_stiffness", "muscle_viscosity", "reflex", "lengths", "masses")


def _factor(rng: np.random.Generator, cv: float, size: int | None = None):
    if cv == 0:
        return np.ones(size) if size else 1.0
    s = np.sqrt(np.log1p(cv * cv))
    return np.exp(s * rng.standard_normal(size) - 0.5 * s * s)


def draw_population(spread: dict[str, Any], n: int, *, seed: int | None = 0) -> list[ArmSubject]:
    """`n` subjects drawn around the spread's base subject (see the module docstring)."""
    if not isinstance(spread, dict) or set(spread) - {"subject", "cv", "posture_sd_deg"}:
        raise SubjectError("a spread must be an object with keys subject, cv, posture_sd_deg")
    if int(n) != n or n < 1:
        raise SubjectError(f"invalid value for the 'n' parameter: expected a positive integer, but got {n!r}")
    base = ArmSubject.from_dict(spread.get("subject") or {"type": "arm"})
    cv = spread.get("cv", {})
    if not isinstance(cv, dict) or set(cv) - set(SPREAD_KEYS):
        raise SubjectError(f"spread 'cv' must be an object with keys among {', '.join(SPREAD_KEYS)}, but got {cv!r}")
    if any(not (isinstance(v, (int, float)) and 0 <= v < 10) for v in cv.values()):
        raise SubjectError(f"spread 'cv' values must be numbers in [0, 10), but got {cv!r}")
    sd = np.radians(np.broadcast_to(np.asarray(spread.get("posture_sd_deg", 0.0), dtype=float), base.q0.shape))
    rng = np.random.default_rng(seed)
    out = []
    width = len(str(n - 1))
    for i in range(int(n)):
        c = base.chain
        fl = _factor(rng, cv.get("lengths", 0.0), c.n_links)
        fm = _factor(rng, cv.get("masses", 0.0), c.n_links)
        chain = PlanarChain(lengths=c.lengths * fl, masses=c.masses * fm, inertias=c.inertias * fm * fl**2,
                            com=c.com * fl)
        m = base.muscles
        muscles = Muscles(moment_arms=m.moment_arms, coactivation=m.coactivation,
                          stiffness=m.stiffness * _factor(rng, cv.get("muscle_stiffness", 0.0), m.stiffness.size),
                          viscosity=m.viscosity * _factor(rng, cv.get("muscle_viscosity", 0.0), m.viscosity.size))
        fr = _factor(rng, cv.get("reflex", 0.0))
        reflex = Reflex(position_gain=base.reflex.position_gain * fr, velocity_gain=base.reflex.velocity_gain * fr,
                        delay=base.reflex.delay)
        q0 = base.q0 + sd * rng.standard_normal(base.q0.shape)
        out.append(replace(base, chain=chain, muscles=muscles, reflex=reflex, q0=q0, name=f"{base.name}-{i:0{width}d}"))
    return out

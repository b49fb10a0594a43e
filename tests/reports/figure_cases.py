"""Every figure of reports/plots*.py, drawn on small synthetic fits, for the tests that check all of them alike
(fit to print: tests/reports/test_figures_print.py; one palette: tests/reports/test_palette.py).

`FIGURES` maps a name to a function that draws that figure and returns it. The fits are made once per process
(functools.cache) and their warnings (short records) are not what these tests are about.
"""

import functools
import warnings

import numpy as np

from ident import Stiffness
from protocols import ramp_and_hold, stochastic
from synthetic import ArmSubject, LinearSubject, PlanarChain

K1 = np.array([[40.0]])
K2 = np.array([[300.0, -40.0], [20.0, 200.0]])
K3 = np.array([[400.0, 30.0, -20.0], [40.0, 300.0, 25.0], [-20.0, 5.0, 250.0]])


def _quiet(fn):
    @functools.cache
    @functools.wraps(fn)
    def inner():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return fn()
    return inner


@_quiet
def plane_recording():
    return LinearSubject(K=K2, B=5.0 * np.eye(2), M=1.2 * np.eye(2)).simulate(
        stochastic(0.002, 10.0, 6.0, seed=1, dof=2), seed=2)


@_quiet
def joint_recording():
    return LinearSubject(K=K1, B=[[0.5]], M=[[0.02]], coordinates="joint").simulate(
        stochastic(0.03, 10.0, 12.0, seed=1, dof=1), seed=2)


@_quiet
def frf_fit():
    from ident import fit_frf

    return fit_frf(plane_recording(), segment=2.0)


@_quiet
def joint_frf_fit():
    from ident import fit_frf

    return fit_frf(joint_recording(), segment=2.0)


@_quiet
def irf_fit():
    from ident import fit_irf

    return fit_irf(plane_recording(), max_lag=0.02)


@_quiet
def joint_irf_fit():
    from ident import fit_irf

    return fit_irf(joint_recording(), max_lag=0.03)


@_quiet
def cascade_fit():
    from ident import fit_cascade
    from tests.ident.cascade_cases import cascade_recording

    return fit_cascade(cascade_recording(0, duration=10.0, bandwidth=15.0))


@_quiet
def static_fit():
    from ident import fit_static

    return fit_static(LinearSubject(K=K2).simulate(ramp_and_hold(repetitions=2, seed=1), seed=2))


@_quiet
def joint_static_fit():
    from ident import fit_static

    return fit_static(LinearSubject(K=K1, coordinates="joint").simulate(
        ramp_and_hold(amplitude=0.05, repetitions=3, seed=1, dof=1), seed=2))


@_quiet
def kalman_fit():
    from ident import fit_kalman

    rec = LinearSubject(K=np.eye(2) * 200, K_final=np.eye(2) * 400).simulate(stochastic(duration=4.0, seed=1), seed=1)
    return fit_kalman(rec, process_noise=0.1), rec.metadata["truth"]["K_t"]


def _ellipse():
    from reports.plots import plot_stiffness_ellipse

    return plot_stiffness_ellipse(Stiffness(K2), curl_ci=(20.0, 40.0), title="Demo arm, q = (45, 90) deg")


def _potential(surface):
    from reports.plots import plot_potential

    return lambda: plot_potential(Stiffness(K2), surface=surface)


def _pincushion():
    from reports.plots import plot_pincushion

    return plot_pincushion(Stiffness(K2))


def _frf():
    from reports.plots_impedance import plot_frf

    return plot_frf(frf_fit())


def _joint_frf():
    from reports.plots_impedance import plot_frf

    return plot_frf(joint_frf_fit())


def _irf():
    from reports.plots_impedance import plot_irf

    return plot_irf(irf_fit())


def _joint_irf():
    from reports.plots_impedance import plot_irf

    return plot_irf(joint_irf_fit())


def _cascade():
    from reports.plots_limb import plot_cascade

    return plot_cascade(cascade_fit())


def _delay_profile():
    from reports.plots_limb import plot_delay_profile

    return plot_delay_profile(cascade_fit())


def _ellipsoid():
    from reports.plots_space import plot_stiffness_ellipsoid

    return plot_stiffness_ellipsoid(Stiffness(K3))


def _joint():
    from reports.plots_space import plot_joint_stiffness

    return plot_joint_stiffness(Stiffness(K1), ci=(38.0, 42.0),
                                units={"position": "rad", "force": "N m", "K": "N m/rad"})


def _ellipses_by_posture():
    from reports.plots import plot_ellipses_by_posture

    def row(K, posture, condition):
        return {"dof": 2, "Kxx": K[0][0], "Kxy": K[0][1], "Kyx": K[1][0], "Kyy": K[1][1], "posture": posture,
                "condition": condition}

    return plot_ellipses_by_posture([
        row([[300, 40], [0, 200]], "q = (45.0, 90.0) deg", "pre"), row([[320, 10], [30, 210]], "q = (45.0, 90.0) deg", "post"),
        row([[500, 0], [0, 150]], "q = (30.0, 60.0) deg", "pre"), row([[450, -30], [10, 160]], "q = (30.0, 60.0) deg", "post"),
        row([[200, 0], [20, 350]], "q = (60.0, 120.0) deg", "co-contraction")])


def _postures():
    from reports.plots_limb import plot_postures

    arm = ArmSubject()
    qs = [np.radians(q) for q in ([30, 100], [45, 90], [60, 70])]
    return plot_postures(arm.chain, qs, [ArmSubject(q0=q).endpoint_stiffness() for q in qs])


def _mobility():
    from reports.plots_limb import plot_mobility

    chain = PlanarChain.uniform_rods([3.0, 2.0, 1.0])
    return plot_mobility(chain, [np.radians([60.0, 40.0, -10.0]), np.radians([80.0, 30.0, 10.0])])


def _timecourse():
    from reports.plots_limb import plot_stiffness_timecourse

    fit, truth = kalman_fit()
    return plot_stiffness_timecourse(fit, truth=truth)


def _residuals():
    from reports.plots_limb import plot_residuals

    return plot_residuals(static_fit())


def _joint_residuals():
    from reports.plots_limb import plot_residuals

    return plot_residuals(joint_static_fit())


def _curl_significance():
    from reports.plots import plot_curl_significance

    rng = np.random.default_rng(5)
    rows = [{"antisym_ratio": float(r), "curl_p": float(p), "flag": bool(p < 0.05 and r >= 0.05)}
            for r, p in zip(rng.uniform(0, 0.3, 12), 10 ** -rng.uniform(0, 8, 12))]
    return plot_curl_significance(rows)


FIGURES = {"ellipse": _ellipse, "potential": _potential(False), "potential surface": _potential(True),
           "pincushion": _pincushion, "frf": _frf, "frf joint": _joint_frf, "irf": _irf, "irf joint": _joint_irf,
           "cascade": _cascade, "delay profile": _delay_profile, "ellipsoid": _ellipsoid, "joint": _joint,
           "ellipses by posture": _ellipses_by_posture, "postures on the arm": _postures, "mobility": _mobility,
           "time course": _timecourse, "residuals": _residuals, "residuals joint": _joint_residuals,
           "curl significance": _curl_significance}

"""The simulator's time loop for one two-link subject, in Python floats.

`synthetic.simulator.simulate` integrates the same equations vectorised over a
batch axis; with 1-3 subjects each numpy call there costs more than its
arithmetic (a Runge-Kutta step was about 160 numpy calls, 0.4-0.85 ms), while
the same step of one two-link arm is a few hundred float operations. So a
batch of two-link arms runs here, subject by subject: the same classical
Runge-Kutta step, the closed-form dynamics of `BatchChain._dynamics2`, the same
reflex history and interpolation, equal to the vectorised loop to rounding
(tested): 20x faster for one subject, 3x for 8; from about 25 subjects the
vectorised loop is faster (`simulator.SCALAR_MAX_SUBJECTS`).
"""

from __future__ import annotations

from math import cos, isfinite, sin

from numpy.typing import NDArray

__all__ = ["integrate_two_link"]


def integrate_two_link(p: dict, command: tuple[list, ...], equilibrium, sub: int, steps: int, h: float,
                       out: tuple[NDArray, ...], progress=None) -> bool:
    """Integrate one subject; fill `out` = (q, x, force, x_cmd) log arrays (n_log, 2) each. Returns False when
    the state stopped being finite (the caller raises its error).

    p holds the subject's constants: l1, l2, a2 (m2 l1 r2), m90 (M at q2 = 90 deg, row-major), Kr, Br, R, Rv,
    Gp, Gv (2x2 nested lists), delay (steps), rectify, tremor (amp, w, phase x, phase y), q0 and x0 (the
    posture's hand). `command` is
    the displacement and its velocity on the half-step grid as lists (dx, dy, vx, vy); `equilibrium` is None
    for a fixed posture, else (x_eq, xd_eq, q_eq, qd_eq) as (grid, 2) arrays.
    """
    l1, l2, a2 = p["l1"], p["l2"], p["a2"]
    m00, m01, m10, m11 = p["m90"]
    kr, br = p["Kr"], p["Br"]
    (r00, r01), (r10, r11) = p["R"]
    (v00, v01), (v10, v11) = p["Rv"]
    (g00, g01), (g10, g11) = p["Gp"]
    (w00, w01), (w10, w11) = p["Gv"]
    delay, rectify = p["delay"], p["rectify"]
    amp, omega, ph0, ph1 = p["tremor"]
    reflex = any((g00, g01, g10, g11, w00, w01, w10, w11))
    dx, dy, vx, vy = command
    if equilibrium is None:
        x0, y0 = p["x0"]
        eq = None
    else:
        eq = [a.tolist() for a in equilibrium]
    t0, t_step = p["t0"], h / 2

    def stage(i):
        """(x_cmd, y_cmd, vx_cmd, vy_cmd, q1_eq, q2_eq, qd1_eq, qd2_eq, tremor x, tremor y) at half-step i."""
        if eq is None:
            xe, ye, xde, yde, qe1, qe2, qde1, qde2 = x0, y0, 0.0, 0.0, p["q0"][0], p["q0"][1], 0.0, 0.0
        else:
            (xe, ye), (xde, yde), (qe1, qe2), (qde1, qde2) = eq[0][i], eq[1][i], eq[2][i], eq[3][i]
        if amp:
            t = t0 + i * t_step
            tx, ty = amp * sin(omega * t + ph0), amp * sin(omega * t + ph1)
        else:
            tx = ty = 0.0
        return xe + dx[i], ye + dy[i], xde + vx[i], yde + vy[i], qe1, qe2, qde1, qde2, tx, ty

    def kinematics(q1, q2, qd1, qd2):
        c1, s1, c12, s12 = cos(q1), sin(q1), cos(q1 + q2), sin(q1 + q2)
        j00, j01, j10, j11 = -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12
        return j00, j01, j10, j11, j10, l1 * s1 + l2 * s12, j00 * qd1 + j01 * qd2, j10 * qd1 + j11 * qd2

    def accel(q1, q2, qd1, qd2, s, tr0, tr1):
        j00, j01, j10, j11, x, y, vxh, vyh = kinematics(q1, q2, qd1, qd2)
        c2, s2 = cos(q2), sin(q2)
        fx = kr * (s[0] - x) + br * (s[2] - vxh) + s[8]
        fy = kr * (s[1] - y) + br * (s[3] - vyh) + s[9]
        as2 = a2 * s2
        e1, e2, ed1, ed2 = q1 - s[4], q2 - s[5], qd1 - s[6], qd2 - s[7]
        rhs0 = tr0 + as2 * (2.0 * qd1 + qd2) * qd2 - (r00 * e1 + r01 * e2) - (v00 * ed1 + v01 * ed2) + fx * j00 + fy * j10
        rhs1 = tr1 - as2 * qd1 * qd1 - (r10 * e1 + r11 * e2) - (v10 * ed1 + v11 * ed2) + fx * j01 + fy * j11
        a00, a01, a10 = m00 + 2.0 * a2 * c2, m01 + a2 * c2, m10 + a2 * c2
        det = a00 * m11 - a01 * a10
        return (m11 * rhs0 - a01 * rhs1) / det, (a00 * rhs1 - a10 * rhs0) / det

    def torque(e1, e2, ed1, ed2):
        if rectify:
            ed1, ed2 = max(ed1, 0.0), max(ed2, 0.0)
        return -(g00 * e1 + g01 * e2) - (w00 * ed1 + w01 * ed2), -(g10 * e1 + g11 * e2) - (w10 * ed1 + w11 * ed2)

    out_q, out_x, out_f, out_cmd = out

    def log(k, q1, q2, qd1, qd2, s):
        *_, x, y, vxh, vyh = kinematics(q1, q2, qd1, qd2)
        out_q[k] = q1, q2
        out_x[k] = x, y
        out_cmd[k] = s[0], s[1]
        out_f[k] = -(kr * (s[0] - x) + br * (s[2] - vxh)), -(kr * (s[1] - y) + br * (s[3] - vyh))

    q1, q2 = p["q0"]
    qd1 = qd2 = 0.0
    s0 = stage(0)
    log(0, q1, q2, qd1, qd2, s0)
    hist: list[tuple[float, float, float, float]] = []
    zero = (0.0, 0.0, 0.0, 0.0)
    report = max(1, steps // 100)
    half, sixth = 0.5 * h, h / 6.0
    try:
        for k in range(steps):
            s_mid, s1 = stage(2 * k + 1), stage(2 * k + 2)
            t0r = t0r2 = tmr = tmr2 = t1r = t1r2 = 0.0
            if reflex:  # the state `delay` steps before each stage (simulate's loop: the same rule)
                hist.append((q1 - s0[4], q2 - s0[5], qd1 - s0[6], qd2 - s0[7]))
                lag0 = k - delay
                lag1 = lag0 + 1 if delay > 0 else lag0
                d0 = hist[lag0] if lag0 >= 0 else zero
                d1 = hist[lag1] if lag1 >= 0 else zero
                t0r, t0r2 = torque(*d0)
                t1r, t1r2 = torque(*d1)
                tmr, tmr2 = torque(*(0.5 * (a + b) for a, b in zip(d0, d1)))
            a1, b1 = accel(q1, q2, qd1, qd2, s0, t0r, t0r2)
            q21, q22, v21, v22 = q1 + half * qd1, q2 + half * qd2, qd1 + half * a1, qd2 + half * b1
            a2_, b2 = accel(q21, q22, v21, v22, s_mid, tmr, tmr2)
            q31, q32, v31, v32 = q1 + half * v21, q2 + half * v22, qd1 + half * a2_, qd2 + half * b2
            a3, b3 = accel(q31, q32, v31, v32, s_mid, tmr, tmr2)
            q41, q42, v41, v42 = q1 + h * v31, q2 + h * v32, qd1 + h * a3, qd2 + h * b3
            a4, b4 = accel(q41, q42, v41, v42, s1, t1r, t1r2)
            q1, q2 = q1 + sixth * (qd1 + 2 * v21 + 2 * v31 + v41), q2 + sixth * (qd2 + 2 * v22 + 2 * v32 + v42)
            qd1, qd2 = qd1 + sixth * (a1 + 2 * a2_ + 2 * a3 + a4), qd2 + sixth * (b1 + 2 * b2 + 2 * b3 + b4)
            s0 = s1
            if (k + 1) % sub == 0:
                if not (isfinite(qd1) and isfinite(qd2)):
                    return False
                log((k + 1) // sub, q1, q2, qd1, qd2, s1)
            if progress is not None and k % report == 0:
                progress(k / steps)
    except (ValueError, OverflowError, ZeroDivisionError):  # cos(inf), a singular mass matrix: diverged
        return False
    return True

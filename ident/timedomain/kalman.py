"""Kalman K(t): random-walk parameters, measurement and process noise by maximum likelihood.

Model, at the filter's instants k (position and force filtered and
differentiated as in `ident.timedomain.dynamic`, thinned to `rate` Hz):

    z_k = H_k theta_k + e_k,      theta_k = theta_{k-1} + w_k,

with theta = (F0, K, B, M) (d + 3 d^2 entries, row-major, for d = 1, 2 or 3
coordinates: 14 in the plane), H_k the regressors (1, -d, -v, -a) of each of
the d force rows, w_k ~ N(0, Q dt) and e_k the measurement noise. Q is
diagonal with one variance per parameter group: K diagonal, K off-diagonal
(none for d = 1), B and F0 (each q_g^2 times the square of the group's scale
from the time-invariant fit, the RMS of its entries ||.||_F / d, so q_g is a
fractional change per sqrt(s)); M is held constant. A group at the lower
bound `Q_FLOOR` is, to the filter, constant.

Steps:

1. Noise model. Residuals of local least-squares fits (parameters linear in
   time over `LOCAL_WINDOW_S` windows) estimate e_k without the smoother; a
   VAR(p) of them (order by BIC, up to `MAX_AR_ORDER`), A(L) e_k = u_k,
   pre-whitens both sides: A(L) z_k = [A(L) H]_k theta_k + u_k, exact for a
   constant theta and to first order in the drift over p samples. (Residuals of
   the smoother itself are not used: the random walk absorbs part of the
   low-frequency noise, and the whitened noise then stays coloured; its bands
   were 2x too wide in our tests.)
2. Maximum likelihood. The d x d covariance R of u_k (d log SDs and the atanh
   of the d (d - 1) / 2 canonical partial correlations, which keep R positive
   definite; in the plane the one correlation) and the log q_g maximise the prediction-error
   log-likelihood, by Levenberg-damped Newton steps on finite-difference
   derivatives; the filter is batched over the parameter sets of one step
   (`kalman_loglik`, Joseph-form updates). Then each drifting group faces a
   likelihood-ratio test against constancy (`DRIFT_LR`, 1 %); the groups
   that fail it are held constant and the rest re-estimated.
3. Smoothing: filterpy's KalmanFilter (`batch_filter`) and RTS smoother.
4. Errors in variables: encoder noise on position enters d, v and a, and the
   whitening amplifies it; the estimates are multiplied by (A - N)^-1 A
   (A the whitened information, N its expected part from encoder noise, whose
   SD comes from fifth differences), which removes the first-order bias of the
   whitened estimator (2 SE at 20 um and a 30 Hz cutoff in our tests).
5. Bands: the variance of the smoothed path over repeated noise, given the
   path (`_noise_cov`), +/- z of it with normal quantiles. The Bayesian
   posterior variance also counts the random walk's prior spread of paths,
   and covered a 200 -> 600 N/m ramp 100 % of the time.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from protocols.errors import DesignError, RecordingError
from protocols.recording import Recording

from ..kinematics import MAX_NOISE_SHARE, encoder_noise_sd, filtered_kinematics
from .dynamic import fit_dynamic
from ..hac import MAX_VAR_EIGENVALUE, _var_fit
from ..stiffness import CURL_CONTRASTS

__all__ = ["fit_kalman", "kalman_loglik", "PROCESS_NOISE_GROUPS", "process_noise_groups", "Q_FLOOR", "MAX_AR_ORDER"]

#: Parameter groups that drift, each with its own process noise; M is constant. For one coordinate
#: (d = 1) there is no "K_offdiagonal" (`process_noise_groups`).
PROCESS_NOISE_GROUPS = ("K_diagonal", "K_offdiagonal", "B", "F0")
#: Bounds on each q_g (fractional change per sqrt(s)).
Q_FLOOR, Q_CEIL = 1e-4, 3.0
#: 1 % critical value of the 50:50 chi2(0)/chi2(1) mixture: the likelihood-ratio test of a group's drift.
DRIFT_LR = 5.411894431054342
#: Window (s) of the local fits whose residuals give the noise model.
LOCAL_WINDOW_S = 4.0
#: Highest VAR order tried for the pre-whitening of the measurement noise.
MAX_AR_ORDER = 10


def process_noise_groups(d: int) -> dict[str, list[int]]:
    """The drifting groups of d coordinates and their entries in theta = (F0, vec K, vec B, vec M):
    {'K_diagonal': [2, 5], 'K_offdiagonal': [3, 4], 'B': [6, 7, 8, 9], 'F0': [0, 1]} in the plane."""
    k = [d + i * d + j for i in range(d) for j in range(d)]
    groups = {"K_diagonal": [k[i * d + i] for i in range(d)],
              "K_offdiagonal": [k[i * d + j] for i in range(d) for j in range(d) if i != j],
              "B": list(range(d + d * d, d + 2 * d * d)), "F0": list(range(d))}
    return {name: groups[name] for name in PROCESS_NOISE_GROUPS if groups[name]}


def _n_state(d: int) -> int:
    return d + 3 * d * d


def _dof_of(n: int) -> int:
    """d from the state's size d + 3 d^2."""
    return {_n_state(d): d for d in (1, 2, 3)}[n]


def kalman_loglik(z: NDArray, H: NDArray, q_var: NDArray, R: NDArray, x0: NDArray, p0: NDArray) -> NDArray:
    """Prediction-error log-likelihoods of random-walk models, batched over parameter sets.

    z (m, d) and H (m, d, n) are shared; q_var (b, n) are the per-step process
    variances and R (b, d, d) the measurement covariances of b models. Returns (b,).
    Equal to filterpy's summed `log_likelihood` (tested).
    """
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # an indefinite S gives nan: -inf
        return _loglik(z, H, q_var, R, x0, p0)


def _logdet(S: NDArray) -> NDArray:
    """log det of a batch of d x d covariances (nan where one is not positive definite)."""
    d = S.shape[-1]
    if d == 1:
        return np.log(S[:, 0, 0])
    if d == 2:
        return np.log(S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0])
    sign, logdet = np.linalg.slogdet(S)
    return np.where(sign > 0, logdet, np.nan)


def _loglik(z, H, q_var, R, x0, p0):
    b, n = q_var.shape
    m, d = z.shape
    x = np.broadcast_to(x0, (b, n)).copy()
    P = np.broadcast_to(p0, (b, n, n)).copy()
    Q = np.zeros((b, n, n))
    Q[:, np.arange(n), np.arange(n)] = q_var
    Ht = np.ascontiguousarray(np.transpose(H, (0, 2, 1)))  # (m, n, d)
    # the innovations and their covariances are kept, and the likelihood's terms formed after the loop in a
    # few whole-array calls: the loop's cost is the number of numpy calls per step, not their size
    S_all = np.empty((m, b, d, d))
    e_all = np.empty((m, b, d))
    plane = d == 2
    # H is shared by the b models: a product with it is one (b n, n) @ (n, d) matrix product, not b small ones
    # (numpy's batched matmul of tiny matrices costs a BLAS call each)
    for k in range(m):
        P += Q
        PH = (P.reshape(b * n, n) @ Ht[k]).reshape(b, n, d)
        HP = H[k] @ P  # not (P H')': P drifts from symmetry, and in space that moved the likelihood by 0.05
        S = np.matmul(H[k], PH, out=S_all[k])
        S += R
        e = np.subtract(z[k], x @ Ht[k], out=e_all[k])
        if plane:  # the 2x2 inverse as the adjugate over the determinant: the generic call costs more
            det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
            G = (PH @ (S[:, ::-1, ::-1] * _ADJUGATE_SIGNS)) / det[:, None, None]  # (b, n, d)
        else:
            G = PH @ np.linalg.inv(S)
        x += (G @ e[:, :, None])[:, :, 0]
        # Joseph form: P = (I - G H) P (I - G H)' + G R G', which stays positive definite when one
        # update shrinks P by orders of magnitude (the short form lost it at the optimum in our tests)
        # A P A' with A = I - G H, without forming A: (A P) = P - G (H P), (A P) A' = (A P) - ((A P) H') G',
        # and the two products with G' in one: P = A P + (G R - (A P) H') G'
        AP = P - G @ HP
        W = G @ R - (AP.reshape(b * n, n) @ Ht[k]).reshape(b, n, d)
        P = AP + W @ G.transpose(0, 2, 1).copy()
    S_all, e_all = S_all.reshape(m * b, d, d), e_all.reshape(m * b, d)
    if plane:  # log det S and e' S^-1 e in closed form
        s00, s01, s10, s11 = S_all[:, 0, 0], S_all[:, 0, 1], S_all[:, 1, 0], S_all[:, 1, 1]
        det = s00 * s11 - s01 * s10
        e0, e1 = e_all[:, 0], e_all[:, 1]
        terms = np.log(det) + (s11 * e0 * e0 - (s01 + s10) * e0 * e1 + s00 * e1 * e1) / det
    else:
        quad = np.einsum("ki,ki->k", e_all, np.linalg.solve(S_all, e_all[:, :, None])[:, :, 0])
        terms = _logdet(S_all) + quad
    return -0.5 * terms.reshape(m, b).sum(axis=0) - 0.5 * d * m * np.log(2 * np.pi)


_ADJUGATE_SIGNS = np.array([[1.0, -1.0], [-1.0, 1.0]])


def _local_residuals(z: NDArray, H: NDArray, window: int) -> NDArray:
    """Residuals of least-squares fits with parameters linear in time, window by window.

    They estimate the measurement noise without the smoother: a random-walk fit absorbs part of
    the low-frequency noise, and an AR model of its residuals then leaves the noise coloured.
    """
    m = z.shape[0]
    out = np.empty_like(z)
    edges = np.linspace(0, m, max(1, m // window) + 1).astype(int)
    for lo, hi in zip(edges[:-1], edges[1:]):
        tau = np.linspace(-1.0, 1.0, hi - lo)[:, None, None]
        X = np.concatenate([H[lo:hi], tau * H[lo:hi]], axis=2).reshape(z.shape[1] * (hi - lo), -1)
        y = z[lo:hi].reshape(-1)
        out[lo:hi] = (y - X @ np.linalg.lstsq(X, y, rcond=None)[0]).reshape(-1, z.shape[1])
    return out


def _ar_order(resid: NDArray):
    """VAR(p) model of the residuals, A(L) e = u, order 0..`MAX_AR_ORDER` by BIC: (order, [A_1..A_p])."""
    best = (np.inf, 0, [])
    m, d = resid.shape
    n_eff = m - MAX_AR_ORDER
    for order in range(0, MAX_AR_ORDER + 1):
        mats: list = []
        v = resid
        if order:
            mats, v, radius = _var_fit(resid, order)
            if radius >= MAX_VAR_EIGENVALUE:
                continue
        v = v[-n_eff:]
        bic = np.linalg.slogdet(v.T @ v / n_eff)[1] + np.log(n_eff) * d * d * order / n_eff
        if bic < best[0]:
            best = (bic, order, mats)
    return best[1], best[2]


def _correlation(z: NDArray) -> NDArray:
    """Correlation matrices (b, d, d) from canonical partial correlations z (b, d (d - 1) / 2) in (-1, 1),
    (z_10, z_20, z_21, ...): C = L L' with L[i, j] = z_ij sqrt(1 - sum_(k<j) L[i, k]^2) below the
    diagonal; positive definite for any z, and C[1, 0] = z_10 (in the plane, the correlation)."""
    b, d = z.shape[0], _n_corr_dof(z.shape[1])
    L = np.zeros((b, d, d))
    L[:, 0, 0] = 1.0
    c = 0
    for i in range(1, d):
        for j in range(i):
            L[:, i, j] = z[:, c] * np.sqrt(1.0 - np.sum(L[:, i, :j] ** 2, axis=1))
            c += 1
        L[:, i, i] = np.sqrt(np.clip(1.0 - np.sum(L[:, i, :i] ** 2, axis=1), 0.0, None))
    C = L @ np.transpose(L, (0, 2, 1))
    C[:, np.arange(d), np.arange(d)] = 1.0
    return C


def _n_corr_dof(n_corr: int) -> int:
    return {0: 1, 1: 2, 3: 3}[n_corr]


def _partial_correlations(corr: NDArray) -> NDArray:
    """The inverse of `_correlation` for one correlation matrix: its canonical partial correlations."""
    d = corr.shape[0]
    L = np.zeros((d, d))
    out = []
    for i in range(d):
        for j in range(i):
            L[i, j] = (corr[j, i] - L[i, :j] @ L[j, :j]) / L[j, j]  # the upper triangle, as np.corrcoef's [0, 1]
            out.append(L[i, j] / np.sqrt(max(1.0 - float(L[i, :j] @ L[i, :j]), 1e-300)))
        L[i, i] = np.sqrt(max(1.0 - float(L[i, :i] @ L[i, :i]), 1e-300))
    return np.array(out)


def _unpack(theta: NDArray, block: NDArray, dt: float, fixed_q: float | None):
    """theta (b, G + d + d (d - 1) / 2), without the G log q_g with `fixed_q`: (log q_g..., log sd of each
    force row, atanh of the partial correlations) -> per-step process variances (b, n), R (b, d, d) and q (b, G).
    In the plane (b, 7): (log q_g x 4, log sd_x, log sd_y, atanh rho)."""
    b = theta.shape[0]
    d = _dof_of(block.size)
    groups = process_noise_groups(d)
    n_groups = len(groups)
    q = np.exp(theta[:, :n_groups]) if fixed_q is None else np.full((b, n_groups), fixed_q)
    noise = theta[:, theta.shape[1] - d - d * (d - 1) // 2 :]
    q_var = np.zeros((b, block.size))
    for g, idx in enumerate(groups.values()):
        q_var[:, idx] = (q[:, g : g + 1] * block[idx]) ** 2 * dt
    sd = np.exp(noise[:, :d])
    corr = _correlation(np.tanh(noise[:, d:]))
    R = np.empty((b, d, d))
    for i in range(d):
        R[:, i, i] = sd[:, i] * sd[:, i]
        for j in range(i + 1, d):
            R[:, i, j] = R[:, j, i] = corr[:, i, j] * sd[:, i] * sd[:, j]
    return q_var, R, q


#: Fractions of the undamped Newton step also tried (`_maximise`)
_FRACTIONS = 0.5 ** np.arange(1, 5)


def _maximise(z, H, x0, p0, block, dt, fixed_q, start, lower, upper, max_iter: int = 40):
    """Maximise the log-likelihood over theta by Levenberg-damped Newton steps.

    Each iteration evaluates, in one batched filter pass, the gradient and Hessian by finite
    differences (h = 1e-3 in theta), then, in a second pass, the Newton step at six dampings,
    and keeps the best; theta stays within [lower, upper]. Stops when the gain is below 1e-3.
    Returns (theta, log-likelihood).

    A group without drift has its likelihood flat towards q = 0: there each Newton step moves its
    log q by about -1 and gains e^-1 of the last, so reaching the floor took 8-10 of these iterations.
    The second pass also tries the undamped step with each group it lowers set at the floor (and with
    all of them): the floor is taken in one iteration when its likelihood is the highest.
    From the floor, a drift the likelihood supports is climbed where the likelihood is convex in log q:
    the undamped step overshoots (+7 for a climb of +3) and the damped ones moved it by 0.1 an iteration
    (18 iterations on a 20 s record); the pass also tries 1/2, 1/4, 1/8 and 1/16 of the undamped step.
    A group at the floor has no cross-differences with the others: its step is along its own gradient and
    curvature (it leaves the floor when its gradient is positive), and the others' is Newton's with it held,
    the projected step (the full one's coupling to a move that the floor clips away is lost anyway). With every
    group at the floor the first pass is then of 18 models, not 36.
    """
    h, p = 1e-3, start.size
    n_q = 0 if fixed_q is not None else len(process_noise_groups(_dof_of(block.size)))
    eye = np.eye(p)
    damp = np.array([0.0, 0.1, 1.0, 10.0, 100.0, 1e4])

    def ll(points):
        q_var, R, _ = _unpack(points, block, dt, fixed_q)
        out = kalman_loglik(z, H, q_var, R, x0, p0)
        return np.where(np.isfinite(out), out, -1e300)  # finite, so the differences below stay defined

    theta = np.clip(start, lower, upper)
    best = ll(theta[None])[0]
    for _ in range(max_iter):
        centre = theta.clip(lower + h, upper - h)
        free = [i for i in range(p) if not (i < n_q and theta[i] <= lower[i])]  # a group at the floor: docstring
        pairs = [(i, j) for i in free for j in free if j > i]
        pts = np.vstack([centre[None], centre + h * eye, centre - h * eye] + [centre + h * (eye[i] + eye[j]) for i, j in pairs])
        f = ll(pts)
        f0, fp, fm = f[0], f[1 : p + 1], f[p + 1 : 2 * p + 1]
        grad = (fp - fm) / (2 * h)
        hess = np.diag((fp - 2 * f0 + fm) / (h * h))
        for k, (i, j) in enumerate(pairs):
            hess[i, j] = hess[j, i] = (f[2 * p + 1 + k] - fp[i] - fp[j] + f0) / (h * h)
        if not np.all(np.isfinite(grad)) or not np.all(np.isfinite(hess)):
            break
        neg = -hess
        shift = max(0.0, -np.linalg.eigvalsh(neg).min()) + 1e-6 * max(1.0, np.abs(neg).max())
        steps = np.array([np.linalg.solve(neg + (shift + lam) * eye, grad) for lam in damp * max(1.0, np.abs(neg).max()) * 1e-3])
        cands = np.clip(centre + np.vstack([steps, steps[:1] * _FRACTIONS[:, None]]), lower, upper)
        down = [g for g in range(n_q) if steps[0, g] < 0 and cands[0, g] > lower[g]]
        if down:  # the floor candidates (docstring)
            floors = np.repeat(cands[:1], len(down) + (len(down) > 1), axis=0)
            for k, g in enumerate(down):
                floors[k, g] = floors[-1, g] = lower[g]
            cands = np.vstack([cands, floors])
        fc = ll(cands)
        k = int(np.argmax(fc))
        if not fc[k] > best + 1e-3:
            if fc[k] > best:
                theta, best = cands[k], fc[k]
            break
        theta, best = cands[k], fc[k]
    return theta, float(best)


def _prune(z, H, x0, p0, block, dt, theta, loglik, lower, upper):
    """Hold constant (q at `Q_FLOOR`) each group whose drift the likelihood-ratio test does not support.

    The statistic for one group is 2 (l_max - l_0), l_0 with that group's q at the floor and the
    other parameters where they are; under constancy it is a 50:50 mixture of chi2(0) and chi2(1)
    (the null sits on the boundary), whose 1 % point is `DRIFT_LR`. The kept groups and R are then
    re-estimated.
    """
    floor = np.log(Q_FLOOR)
    free = [g for g in range(len(process_noise_groups(_dof_of(block.size)))) if theta[g] > floor + 1e-6]
    if not free:
        return theta, loglik
    pts = np.repeat(theta[None], len(free), axis=0)
    for k, g in enumerate(free):
        pts[k, g] = floor
    q_var, R, _ = _unpack(pts, block, dt, None)
    lr = 2 * (loglik - kalman_loglik(z, H, q_var, R, x0, p0))
    drop = [g for g, stat in zip(free, lr) if not stat > DRIFT_LR]
    if not drop:
        return theta, loglik
    start, lo, hi = theta.copy(), lower.copy(), upper.copy()
    start[drop] = lo[drop] = floor
    hi[drop] = floor
    return _maximise(z, H, x0, p0, block, dt, None, start, lo, hi)


def _smooth(z, H, q_var, R, x0, p0):
    """filterpy's Kalman filter and RTS smoother: smoothed states (m, n) and covariances (m, n, n)."""
    from filterpy.kalman import KalmanFilter

    n = x0.size
    kf = KalmanFilter(dim_x=n, dim_z=z.shape[1])
    kf.x, kf.P, kf.F = x0.copy(), p0.copy(), np.eye(n)
    kf.Q, kf.R = np.diag(q_var), R.copy()
    xs, ps, _, _ = kf.batch_filter(z, Hs=list(H))
    xs_s, ps_s, gains, _ = kf.rts_smoother(xs, ps)
    return xs_s, ps_s, gains


def _noise_cov(ps: NDArray, gains: NDArray, info: NDArray) -> NDArray:
    """Covariance of the smoothed states over repeated noise, given the parameters' path.

    The smoother is linear: theta^ = P (Omega mu + H' R^-1 z) with P = (Omega + I)^-1, Omega the
    random walk's (and the initial state's) precision and I = blockdiag(H_k' R^-1 H_k), so its
    variance given the path is P I P. Block k of it is sum_j P_kj I_j P_jk, and with
    P_kj = J_k P_(k+1)j for j > k (RTS gains J) it is S+_k + P_k (I_k + T_k) P_k, where
    S+_k = J_k (P_(k+1) I_(k+1) P_(k+1) + S+_(k+1)) J_k' and T_(k+1) = J_k' (T_k + I_k) J_k.
    The Bayesian posterior P adds the prior's spread of paths: for a smooth drift such as a ramp
    it over-covers (1.00 for a nominal 0.95 in our tests).
    """
    m, n, _ = ps.shape
    s_plus = np.zeros((m, n, n))
    for k in range(m - 2, -1, -1):
        p1 = ps[k + 1]
        s_plus[k] = gains[k] @ (p1 @ info[k + 1] @ p1 + s_plus[k + 1]) @ gains[k].T
    out = np.empty_like(ps)
    T = np.zeros((n, n))
    for k in range(m):
        out[k] = s_plus[k] + ps[k] @ (info[k] + T) @ ps[k]
        T = gains[k].T @ (T + info[k]) @ gains[k]
    return out


def _regressors(d, v, a):
    """H (m, n_d, n_d + 3 n_d^2): each of the n_d force rows' (1, -d, -v, -a) against (F0, K, B, M) in
    row-major order ((m, 2, 14) in the plane)."""
    m, n_d = d.shape
    H = np.zeros((m, n_d, _n_state(n_d)))
    for row in range(n_d):
        H[:, row, row] = 1.0
        for block, x in enumerate((d, v, a)):
            start = n_d + block * n_d * n_d + n_d * row
            H[:, row, start : start + n_d] = -x
    return H


def _whiten_with(x: NDArray, mats: list) -> NDArray:
    """Apply A(L) = I - sum_j A_j L^j along axis 0 of x (m, d, ...); drops the first p instants."""
    p, m = len(mats), x.shape[0]
    out = x[p:].copy()
    for j, A in enumerate(mats, start=1):
        out -= np.tensordot(x[p - j : m - j], A, axes=([1], [1])).swapaxes(1, -1) if x.ndim == 3 else x[p - j : m - j] @ A.T
    return out


def _eiv_correction(recording: Recording, idx, cutoff, mats, Ht, R, sc, n_rep: int = 4):
    """(A - N)^-1 A: the first-order errors-in-variables correction of the whitened estimator.

    A = sum_k H~_k' R^-1 H~_k of the data, N its expected part from white encoder noise (SD per
    axis from fifth differences), computed by passing `n_rep` seeded white-noise positions
    through the same filter, differences, thinning and whitening. Returns (C, largest share).
    """
    sd = encoder_noise_sd(recording.position)
    Ri = np.linalg.inv(R)
    A = np.einsum("mji,jk,mkl->il", Ht, Ri, Ht)
    if not np.any(sd > 0):
        return np.eye(A.shape[0]), 0.0
    rng = np.random.default_rng(20_011)
    N = np.zeros_like(A)
    for _ in range(n_rep):
        noise = rng.standard_normal(recording.position.shape) * sd
        xn, vn, an, _ = filtered_kinematics(recording.t, noise, None, cutoff=cutoff, at=idx)
        Hn = _regressors(xn - xn.mean(axis=0), vn, an) * sc
        Hn[:, np.arange(Hn.shape[1]), np.arange(Hn.shape[1])] = 0.0  # the constant columns carry no noise
        Hn = _whiten_with(Hn, mats) if mats else Hn
        N += np.einsum("mji,jk,mkl->il", Hn, Ri, Hn) / n_rep
    share = float(np.max(np.abs(np.linalg.eigvals(np.linalg.solve(A, N)))))
    return np.linalg.solve(A - N, A), share


def fit_kalman(recording: Recording, *, process_noise: float | None = None, cutoff: float = 30.0,
               rate: float = 100.0, whiten: bool = True):
    """K(t), B(t) of one recording of d = 1, 2 or 3 coordinates by a random-walk Kalman filter and RTS
    smoother (module docstring); K(t) is (m, d, d), and for d > 1 the result holds the curl's covariance
    at each instant.

    Parameters
    ----------
    process_noise : float, optional
        One q (fractional change per sqrt(s)) for every drifting group. Default:
        each group's q by maximum likelihood, with R.
    cutoff : float
        Low-pass on position and force, Hz.
    rate : float
        Rate of the filter's updates, Hz (default 100).
    whiten : bool
        Pre-whiten coloured measurement noise by a VAR model of the residuals (default True).
    """
    from .ensemble import TimeVaryingFit

    if process_noise is not None and not (np.isfinite(process_noise) and Q_FLOOR <= process_noise <= Q_CEIL):
        raise DesignError(f"invalid value for the 'process_noise' parameter: expected in [{Q_FLOOR:g}, {Q_CEIL:g}] "
                          f"(fractional change per sqrt(s)), but got {process_noise!r}")
    base = fit_dynamic(recording, cutoff=cutoff)
    step = max(1, int(round(recording.rate / rate)))
    trim = int(np.ceil(3.0 / cutoff * recording.rate))
    idx = np.arange(trim, recording.t.size - trim, step)
    if idx.size < 50:
        raise RecordingError(f"{recording.source}: too short for a time-varying fit ({idx.size} filter instants, "
                             "expected at least 50)")
    xf, v, a, z = filtered_kinematics(recording.t, recording.position, recording.force, cutoff=cutoff, at=idx)
    d = xf - xf.mean(axis=0)
    m, dof = idx.size, d.shape[1]
    n, sizes = _n_state(dof), [dof, dof * dof, dof * dof, dof * dof]
    H = _regressors(d, v, a)
    x0 = np.concatenate([np.zeros(dof), base.K.ravel(), base.B.ravel(), base.M.ravel()])
    x0[:dof] = np.mean(z + d @ base.K.T + v @ base.B.T + a @ base.M.T, axis=0)
    # each group's scale: the RMS of its entries, ||.||_F / d (the force's SD for F0)
    scale = [max(float(np.std(z)), 1e-6), max(np.linalg.norm(base.K) / dof, 1e-6),
             max(np.linalg.norm(base.B) / dof, 1e-6), max(np.linalg.norm(base.M) / dof, 1e-6)]
    # the state in units of each group's scale, so the prior covariance is I and the filter well conditioned
    sc = np.repeat(scale, sizes)
    block = np.repeat([1.0, 1.0, 1.0, 0.0], sizes)  # M does not drift
    # the noise model: a VAR of residuals of local fits with parameters linear in time over `LOCAL_WINDOW_S` windows
    resid = _local_residuals(z, H, max(int(round(LOCAL_WINDOW_S / (step / recording.rate))), 100))
    H, x0, p0 = H * sc, x0 / sc, np.eye(n)
    dt = step / recording.rate
    order, mats = _ar_order(resid) if whiten else (0, [])
    zt, Ht = (_whiten_with(z, mats), _whiten_with(H, mats)) if order else (z, H)
    white = _whiten_with(resid, mats) if order else resid
    sd, corr = np.std(white, axis=0), np.atleast_2d(np.corrcoef(white.T))
    np.fill_diagonal(corr, 1.0)
    noise0 = np.concatenate([np.log(sd), np.arctanh(np.clip(_partial_correlations(corr), -0.95, 0.95))])
    groups = process_noise_groups(dof)
    q0 = [] if process_noise is not None else [np.log(0.01)] * len(groups)
    # noise SDs from e^-3 to e^2 times the local fits' residuals'; atanh of the partial correlations in [-3, 3]
    n_corr = dof * (dof - 1) // 2
    lower = np.concatenate([[np.log(Q_FLOOR)] * len(q0), noise0[:dof] - 3, [-3.0] * n_corr])
    upper = np.concatenate([[np.log(Q_CEIL)] * len(q0), noise0[:dof] + 2, [3.0] * n_corr])
    theta, loglik = _maximise(zt, Ht, x0, p0, block, dt, process_noise, np.concatenate([q0, noise0]), lower, upper)
    if process_noise is None:
        theta, loglik = _prune(zt, Ht, x0, p0, block, dt, theta, loglik, lower, upper)
    q_var, R, q = _unpack(theta[None], block, dt, process_noise)
    xs, ps, gains = _smooth(zt, Ht, q_var[0], R[0], x0, p0)
    ps = _noise_cov(ps, gains, np.einsum("mji,jk,mkl->mil", Ht, np.linalg.inv(R[0]), Ht))
    if order:  # the first p instants have no whitened observation: they take the first smoothed state
        xs = np.concatenate([np.repeat(xs[:1], order, 0), xs])
        ps = np.concatenate([np.repeat(ps[:1], order, 0), ps])
    C, share = _eiv_correction(recording, idx, cutoff, mats, Ht, R[0], sc)
    if share > MAX_NOISE_SHARE:
        raise DesignError(f"{recording.source}: encoder noise makes up {share:.0%} of the whitened regressors' "
                          f"information at a {cutoff:g} Hz cutoff (at most {MAX_NOISE_SHARE:.0%}); lower --cutoff")
    xs = (xs @ C.T) * sc
    ps = (C @ ps @ C.T) * np.outer(sc, sc)
    q_groups = {name: float(q[0, g]) for g, name in enumerate(groups)}
    sd = np.sqrt(np.clip(np.einsum("mii->mi", ps), 0, None))
    k_sl, b_sl = slice(dof, dof + dof * dof), slice(dof + dof * dof, dof + 2 * dof * dof)
    contrasts = CURL_CONTRASTS[dof]  # on vec K: the curl's covariance at each instant (none for d = 1)
    curl_cov = None if dof == 1 else np.einsum("ci,mij,dj->mcd", contrasts, ps[:, k_sl, k_sl], contrasts)
    return TimeVaryingFit(t=recording.t[idx], K_t=xs[:, k_sl].reshape(m, dof, dof),
                          K_t_se=sd[:, k_sl].reshape(m, dof, dof), B_t=xs[:, b_sl].reshape(m, dof, dof),
                          B_t_se=sd[:, b_sl].reshape(m, dof, dof), tv_method="kalman", curl_t_cov=curl_cov,
                          source=recording.source, process_noise=max(q_groups.values()),
                          log_likelihoods={"maximum": float(loglik)},
                          n_epochs=len(recording.epochs) if recording.phase is not None else 0,
                          metadata=dict(recording.metadata), process_noise_groups=q_groups,
                          measurement_cov=R[0], whitening_order=order, eiv_correction=share)

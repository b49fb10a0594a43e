"""Small-sample corrected sandwich covariance over epochs (CR2) and Bell-McCaffrey degrees of freedom.

The static fit is the multivariate regression f_i = -K d_i + e_i over epochs
i = 1..n, both force rows on the same design D (n x 2), optionally with fixed
epoch weights w_i (the Huber variant's final weights; below, D, e and the
working covariances are then those of the weighted regression, w_i^1/2 d_i,
w_i^1/2 e_i and the covariance of w_i^1/2 eps_i).
With C = (D^T D)^-1 and the hat matrix P = D C D^T (n x n), epoch i's residual
is e_i = sum_j (I - P)_ij eps_j, so under a working model in which epoch j's
error has covariance Omega_j,

    E[e_i e_i^T] = M_i = sum_j (I - P)_ij^2 Omega_j.

The bias-reduced linearisation (CR2; Bell & McCaffrey 2002, with a working
model as in Pustejovsky & Tipton 2018) replaces e_i by A_i e_i with
A_i = S_i (S_i M_i S_i)^-1/2 S_i, S_i = Omega_i^1/2, so that E[A_i e_i e_i^T A_i]
= Omega_i exactly, and

    Cov(vec K) = (I_2 (x) C) [sum_i (A_i e_i)(A_i e_i)^T (x) d_i d_i^T] (I_2 (x) C),

vec K = (Kxx, Kxy, Kyx, Kyy), is unbiased when the working model holds and
consistent when it does not. With one Omega for every epoch, A_i = I / (1 - h_i)^1/2,
h_i = P_ii, whatever Omega is.

The working model (`working_model`) is the one of real subjects: force and
encoder noise common to the epochs, plus trial-to-trial variability of the
stiffness gain (a factor of mean 1 and variance v on K in epoch i):

    Omega_i = Sigma + v (K d_i)(K d_i)^T.

Sigma (3 numbers) and v (1), with K = K-hat, are fitted by restricted maximum
likelihood (REML: the Gaussian likelihood of the n - 2 error contrasts per force
row, Patterson & Thompson 1971), by Fisher scoring; v >= 0 and Sigma positive
definite. Above REML_MAX_EPOCHS epochs, the method of moments (least squares
of the residuals' outer products on their expectations M_i) replaces it. The
moment estimate alone is too noisy at 8-16 epochs: Sigma is small beside the
gain term, and the fits that lost v to Sigma still gave 1.2-1.4 times the
true SD.

Without the gain term the CR2 SE leaks: the large rank-one variance of the
epochs with the largest K d_i spreads through (I - P) into the others' residuals,
and at 8 epochs and cv 0.03-0.1 the reported curl SE was 1.6-1.8 times the true SD.

Degrees of freedom of a contrast c^T vec K (Bell & McCaffrey 2002; Imbens &
Kolesar 2016): the CR2 variance is sum_i (a_i^T e_i)^2, a_i = A_i^T u_i,
u_i,r = d_i^T C c_r (c_r: c's entries on force row r). With
M_ik = sum_j (I - P)_ij (I - P)_kj a_i^T Omega_j a_k the Satterthwaite df is
(tr M)^2 / tr(M^2), computed under the same working model (the design tool,
`ident.design`, passes the predicted Omega_j).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

__all__ = ["cr2_cov", "bm_df", "bm_dfs", "leverages", "working_model"]


def _weighted(d: NDArray, w: NDArray | None):
    sw = np.ones(d.shape[0]) if w is None else np.sqrt(np.asarray(w, dtype=float))
    dw = d * sw[:, None]
    c = np.linalg.inv(dw.T @ dw)
    return sw, dw, c


def _adjust(h: NDArray) -> NDArray:
    """(1 - h)^-1/2, with the Moore-Penrose convention 0 for an epoch of leverage 1 (its residual is 0)."""
    room = 1.0 - h
    return np.where(room > 1e-10, 1.0 / np.sqrt(np.clip(room, 1e-10, None)), 0.0)


def _sym_power(a: NDArray, power: float) -> NDArray:
    """a^power for a stack of symmetric PSD d x d matrices; eigenvalues below 1e-12 of the largest count as 0."""
    lam, vec = np.linalg.eigh(a)
    top = lam.max(axis=-1, keepdims=True)
    keep = lam > 1e-12 * np.maximum(top, np.finfo(float).tiny)
    lam_p = np.where(keep, np.clip(lam, np.finfo(float).tiny, None) ** power, 0.0)
    return np.einsum("...ij,...j,...kj->...ik", vec, lam_p, vec)


def _adjustments(dw: NDArray, c: NDArray, omega_w: NDArray | None, dof: int = 2) -> tuple[NDArray, NDArray]:
    """(I - P) and the CR2 matrices A_i (n, d, d) for the working covariances `omega_w`: (n, d, d), one per
    epoch; (d, d) or None, one common to all, whose adjustment is 1 / sqrt(1 - h_i) whatever it is. `dof`
    (d) is the number of force rows; the covariances give it when they are per epoch."""
    n = dw.shape[0]
    resid_maker = np.eye(n) - dw @ c @ dw.T
    if omega_w is not None:
        dof = int(np.shape(omega_w)[-1])
    if omega_w is None or np.ndim(omega_w) == 2:
        a = _adjust(1.0 - np.diag(resid_maker))[:, None, None] * np.eye(dof)
        return resid_maker, a
    m = ((resid_maker**2) @ omega_w.reshape(n, dof * dof)).reshape(n, dof, dof)
    s = _sym_power(omega_w, 0.5)
    inner = _sym_power(s @ m @ s, -0.5)
    return resid_maker, s @ inner @ s


def _per_epoch(omega: NDArray, n: int) -> NDArray:
    omega = np.asarray(omega, dtype=float)
    return np.broadcast_to(omega, (n, *omega.shape)) if omega.ndim == 2 else omega


def leverages(d: NDArray, w: NDArray | None = None) -> NDArray:
    """h_i = P_ii of the (weighted) displacement design."""
    _, dw, c = _weighted(d, w)
    return np.einsum("ij,jk,ik->i", dw, c, dw)


#: Epochs up to which the working model is fitted by REML (dense 2(n - 2) covariance); beyond, by moments
#: (the leakage that the gain term corrects falls as 1 / n, and REML's cost as n^3).
REML_MAX_EPOCHS = 150


def _sym_pairs(dof: int) -> list[tuple[int, int]]:
    """The (row, column) of each free entry of a symmetric d x d matrix, row-major: (0, 0), (0, 1), (1, 1) for 2."""
    return [(r, c) for r in range(dof) for c in range(r, dof)]


def _sym_basis(dof: int) -> tuple[NDArray, ...]:
    out = []
    for r, c in _sym_pairs(dof):
        e = np.zeros((dof, dof))
        e[r, c] = e[c, r] = 1.0
        out.append(e)
    return tuple(out)


_PAIR_INDEX = {dof: tuple(np.array(ix) for ix in zip(*_sym_pairs(dof))) for dof in (1, 2, 3)}  # (rows, columns)


def _sym_matrix(theta: NDArray, dof: int) -> NDArray:
    rows, cols = _PAIR_INDEX[dof]
    m = np.zeros((dof, dof))
    m[rows, cols] = m[cols, rows] = theta[: rows.size]
    return m


def _inside_floor(theta: NDArray, dof: int) -> bool:
    """Whether Sigma's smallest eigenvalue is at least 1.01e-6 of its largest (1 or 2 rows, in closed form: the
    eigh call costs more than scoring's step; the margin covers the closed form's rounding)."""
    if dof == 1:
        return bool(theta[0] > 0)
    a, b, c = float(theta[0]), float(theta[1]), float(theta[2])
    mean, radius = 0.5 * (a + c), float(np.hypot(0.5 * (a - c), b))
    return mean - radius >= 1.01e-6 * (mean + radius) and mean + radius > 0


def _psd(theta: NDArray, dof: int = 2) -> NDArray:
    """theta (Sigma's free entries, v) with Sigma's eigenvalues floored at 1e-6 of its largest and v >= 0."""
    if dof <= 2 and _inside_floor(theta, dof):  # nothing to floor: theta as it is (scoring's usual step)
        out = np.array(theta, dtype=float)
        out[-1] = max(out[-1], 0.0)
        return out
    lam, vec = np.linalg.eigh(_sym_matrix(theta, dof))
    lam = np.clip(lam, 1e-6 * max(lam[-1], np.finfo(float).tiny), None)  # eigh's eigenvalues ascend
    s = (vec * lam) @ vec.T
    out = np.empty(_PAIR_INDEX[dof][0].size + 1)
    out[:-1] = s[_PAIR_INDEX[dof]]
    out[-1] = max(theta[-1], 0.0)
    return out


def _moments(q: NDArray, gg: NDArray, obs: NDArray) -> NDArray:
    """(Sigma, v) by least squares of the residuals' outer products on their expectations a_i Sigma + v G_i."""
    n, dof = q.shape[0], obs.shape[-1]
    pairs = _sym_pairs(dof)
    k = len(pairs)
    a = q.sum(axis=1)  # 1 - h_i
    big_g = (q @ gg.reshape(n, dof * dof)).reshape(n, dof, dof)
    scale = np.array([1.0 if r == c else np.sqrt(2.0) for r, c in pairs])  # off-diagonals count twice (Frobenius)
    lhs = np.zeros((n, k, k + 1))
    for e_, (r, s_) in enumerate(pairs):
        lhs[:, e_, e_] = a * scale[e_]
        lhs[:, e_, k] = big_g[:, r, s_] * scale[e_]
    rhs = np.stack([obs[:, r, s_] for r, s_ in pairs], axis=1) * scale
    sol, *_ = np.linalg.lstsq(lhs.reshape(k * n, k + 1), rhs.ravel(), rcond=None)
    return sol


@functools.cache
def _cholesky_map(dof: int):
    """theta (Sigma's free entries, v) as a function of phi (Sigma's lower Cholesky factor, row-major, and s with
    v = s^2): theta(phi), its Jacobian (p, p) and the second derivatives of each theta_k (p, p, p), constants in phi
    as theta is quadratic in it."""
    pairs = _sym_pairs(dof)
    lower = [(i, j) for i in range(dof) for j in range(i + 1)]
    p = len(pairs) + 1
    second = np.zeros((p, p, p))
    for k, (r, c) in enumerate(pairs):  # Sigma_rc = sum_j L_rj L_cj
        for a, (i, j) in enumerate(lower):
            for b, (i2, j2) in enumerate(lower):
                if j == j2:
                    second[k, a, b] = (i == r and i2 == c) + (i == c and i2 == r)
    second[-1, -1, -1] = 2.0

    def theta_of(phi: NDArray) -> tuple[NDArray, NDArray]:
        # theta is quadratic in phi: theta_k = phi' S_k phi / 2, so its Jacobian is S_k phi
        jac = second @ phi  # (p, p): row k is d theta_k / d phi
        return 0.5 * jac @ phi, jac

    return theta_of, second, lower


def _reml(null_basis: NDArray, resid: NDArray, g: NDArray, start: NDArray, iterations: int = 100, *,
          polish: bool = True) -> NDArray:
    """(Sigma, v) by REML on the error contrasts z = N^T e (N: orthonormal basis of D's null space).

    Cov(vec z) = I_(n-2) (x) Sigma + v W W^T, W's column j = N_j (x) K d_j, linear in theta = (Sigma's
    entries, v): the restricted log-likelihood's gradient is (q - F theta) / 2 and its Hessian F / 2 - Q2, with
    F_ab = tr(V^-1 V_a V^-1 V_b), q_a = y' V_a y and Q2_ab = y' V_a V^-1 V_b y for y = V^-1 z (Harville 1977).
    Fisher scoring (theta = F^-1 q, steps halved until the likelihood rises, Sigma's eigenvalues floored at
    1e-6 of its largest) brings theta near the maximum from afar; it converges linearly, and where the maximum
    lies on Sigma's boundary (singular: the epochs' gain variability carries the residuals) it crawls along the
    floor and stops short (at 8 epochs and CV 0.1, a Nelder-Mead search climbs from it on 16 of 30 fits; the
    suite's test). So once its gain falls below 1e-6 of the likelihood's size, Newton's steps in phi = (Sigma's
    Cholesky factor L, s), Sigma = L L' and v = s^2, where Sigma >= 0 and v >= 0 need no constraint, take it
    to the maximum (halved until the likelihood rises; along the direction of upward curvature, doubled while it
    rises, at a saddle; done when the predicted gain is below 1e-12 of the likelihood's size). The search
    then climbs from 1 of those 30 fits (by 0.42, on a ridge where V is nearly singular). `polish` False: scoring
    alone (the test's comparison).
    """
    n, m = null_basis.shape
    dof = resid.shape[1]
    z = (null_basis.T @ resid).ravel()  # (contrast, force row)
    w = (null_basis[:, :, None] * g[:, None, :]).transpose(1, 2, 0).reshape(dof * m, n)
    parts = np.array([np.kron(np.eye(m), e) for e in _sym_basis(dof)] + [w @ w.T])  # (k, N, N), one array:
    # the scoring step's traces and forms are then batched products, not k^2 numpy calls (10 of a fit's 18 ms)

    flat = parts.reshape(parts.shape[0], -1)  # V = theta @ flat, one product (np.tensordot's, without its checks)

    def evaluate(theta):
        try:
            chol = np.linalg.cholesky((theta @ flat).reshape(parts.shape[1:]))
        except np.linalg.LinAlgError:
            return -np.inf, None
        half = np.linalg.solve(chol, z)
        return -np.log(chol.diagonal()).sum() - 0.5 * half @ half, chol

    def derivatives(theta, chol):
        """The pieces of the restricted log-likelihood's gradient and Hessian in theta: F, q, V_a y and V^-1."""
        inv_chol = np.linalg.inv(chol)
        vinv = inv_chol.T @ inv_chol
        vp = vinv @ parts  # (k, N, N)
        y = vinv @ z
        f = np.einsum("aij,bji->ab", vp, vp)  # tr(V^-1 V_a V^-1 V_b)
        py = parts @ y  # V_a y
        return f, py @ y, py, vinv

    theta = start
    loglik, chol = evaluate(theta)
    for _ in range(iterations):
        if chol is None:
            break
        f, q, _, _ = derivatives(theta, chol)
        target = np.linalg.lstsq(f, q, rcond=None)[0]
        for halving in range(30):
            trial = _psd(theta + 0.5**halving * (target - theta), dof)
            ll_trial, chol_trial = evaluate(trial)
            if ll_trial >= loglik:
                break
        else:
            break
        step = np.max(np.abs(trial - theta)) / max(np.max(np.abs(theta)), np.finfo(float).tiny)
        theta, gain, loglik, chol = trial, ll_trial - loglik, ll_trial, chol_trial
        if step < 1e-7 or gain < 1e-6 * max(abs(loglik), 1.0):
            break
    if chol is None or not polish:
        return theta
    return _newton_polish(theta, loglik, chol, evaluate, derivatives, dof)


def _newton_polish(theta, loglik, chol, evaluate, derivatives, dof: int, iterations: int = 30) -> NDArray:
    """`_reml`'s last steps: Newton in (Sigma's Cholesky factor, sqrt v), from theta (Sigma positive definite)."""
    theta_of, second, lower = _cholesky_map(dof)
    rows, cols = np.array(lower).T
    try:  # scoring's Sigma is floored positive definite, unless it never moved from a start that is not
        phi = np.concatenate([np.linalg.cholesky(_sym_matrix(theta, dof))[rows, cols], [np.sqrt(max(theta[-1], 0.0))]])
    except np.linalg.LinAlgError:
        return theta
    theta, jac = theta_of(phi)
    for _ in range(iterations):
        f, q, py, vinv = derivatives(theta, chol)
        grad_t = 0.5 * (q - f @ theta)
        grad = jac.T @ grad_t
        neg = -(jac.T @ (0.5 * f - py @ vinv @ py.T) @ jac + np.tensordot(grad_t, second, 1))  # -Hessian in phi
        curv, vecs = np.linalg.eigh(neg)
        scale = max(float(np.abs(curv).max()), np.finfo(float).tiny)
        if curv[0] < -1e-9 * scale:
            # the likelihood curves up along vecs[:, 0]: a saddle, such as a Cholesky diagonal near 0 whose
            # entry's gradient is positive (Sigma should leave its boundary) but whose own gradient is that
            # times the small diagonal. Walk along it, doubling the step while the likelihood rises
            direction = vecs[:, 0] * (1.0 if vecs[:, 0] @ grad >= 0 else -1.0)
            size, best = 1e-3 * max(float(np.linalg.norm(phi)), np.finfo(float).tiny), None
            for _doubling in range(60):
                trial_theta, trial_jac = theta_of(phi + size * direction)
                ll_trial, chol_trial = evaluate(trial_theta)
                if not ll_trial > (loglik if best is None else best[0]):
                    break
                best = (ll_trial, chol_trial, trial_theta, trial_jac, phi + size * direction)
                size *= 2.0
            if best is not None:
                loglik, chol, theta, jac, phi = best
                continue
            neg = (vecs * np.maximum(curv, 1e-9 * scale)) @ vecs.T  # no rise that way: Newton on the rest
        step = np.linalg.solve(neg, grad)
        predicted = float(grad @ step)
        if not predicted > 1e-12 * max(abs(loglik), 1.0):
            break
        for halving in range(30):
            trial_theta, trial_jac = theta_of(phi + 0.5**halving * step)
            ll_trial, chol_trial = evaluate(trial_theta)
            if ll_trial >= loglik:
                break
        else:
            break
        phi, theta, jac, loglik, chol = phi + 0.5**halving * step, trial_theta, trial_jac, ll_trial, chol_trial
    return _psd(theta, dof)  # Sigma's eigenvalues floored at 1e-6 of its largest, as scoring keeps them


def working_model(d: NDArray, resid: NDArray, k: NDArray) -> NDArray:
    """Omega_i = Sigma + v (K d_i)(K d_i)^T (n, dof, dof) of an unweighted fit, from its residuals (module
    docstring)."""
    n, dof = d.shape
    resid_maker = np.eye(n) - d @ np.linalg.inv(d.T @ d) @ d.T
    g = d @ np.asarray(k, dtype=float).T  # K d_j
    gg = np.einsum("jr,js->jrs", g, g)
    obs = np.einsum("ir,is->irs", resid, resid)
    pooled = obs.sum(axis=0) / (n - dof)  # Sigma-hat = E^T E / (n - dof), the v = 0 solution
    if not np.all(np.linalg.eigvalsh(pooled) > 0):
        return np.broadcast_to(pooled, (n, dof, dof))  # residuals on a subspace: no model to fit
    pairs = _sym_pairs(dof)
    rows, cols = [r for r, _ in pairs], [c for _, c in pairs]
    if n <= REML_MAX_EPOCHS:
        # the null-space basis from D's full SVD; started inside the cone, near the v = 0 solution
        null_basis = np.linalg.svd(d, full_matrices=True)[0][:, dof:]
        v0 = 1e-3 * np.trace(pooled) / np.mean(np.sum(g**2, axis=1))
        theta = _reml(null_basis, resid, g, np.array([*(0.9 * pooled[rows, cols]), v0]))
    else:
        theta = _psd(_moments(resid_maker**2, gg, obs), dof)
    return _sym_matrix(theta, dof)[None, :, :] + theta[-1] * gg


def cr2_cov(d: NDArray, resid: NDArray, w: NDArray | None = None, omega: NDArray | None = None) -> NDArray:
    """CR2 covariance (d^2 x d^2) of vec K from the design `d` (n, d; m), the residuals `resid` (n, d; N),
    weights and the working covariances `omega` ((n, d, d), one per epoch; (d, d) or None, one common)."""
    sw, dw, c = _weighted(d, w)
    n, dof = d.shape
    _, adj = _adjustments(dw, c, omega, dof)
    e = np.einsum("irs,is->ir", adj, resid * sw[:, None])
    g = (e[:, :, None] * dw[:, None, :]).reshape(n, dof * dof)
    bread = np.kron(np.eye(dof), c)
    return bread @ (g.T @ g) @ bread


def bm_df(d: NDArray, contrast: NDArray, omega: NDArray, w: NDArray | None = None) -> float:
    """Bell-McCaffrey df of the CR2 variance of ``contrast @ vec K``.

    `omega` is the working residual covariance of the epochs: one (d, d) matrix
    for all, or (n, d, d), one per epoch (N^2). The CR2 adjustment is the one
    `cr2_cov` makes with the same `omega` (for one common matrix, 1 / sqrt(1 - h_i)).
    """
    return float(bm_dfs(d, np.asarray(contrast, dtype=float)[None], omega, w)[0])


def bm_dfs(d: NDArray, contrasts: NDArray, omega: NDArray, w: NDArray | None = None) -> NDArray:
    """`bm_df` of each row of `contrasts` (k, d^2): the design's adjustments and the products of the residual
    maker with the working covariances, which do not depend on the contrast, formed once."""
    sw, dw, c = _weighted(d, w)
    n, dof = d.shape
    omega = np.asarray(omega, dtype=float)
    resid_maker, adj = _adjustments(dw, c, omega, dof)
    omega_w = _per_epoch(omega, n)
    # m_ik = sum_rs a_is a_kr sum_j M_ij M_kj omega_j,rs: d^2 BLAS products, not an n^3 einsum
    spread = {(r, s_): (resid_maker * omega_w[:, r, s_]) @ resid_maker.T for r in range(dof) for s_ in range(dof)}
    out = np.empty(len(contrasts))
    for k, contrast in enumerate(np.asarray(contrasts, dtype=float)):
        u = dw @ c @ contrast.reshape(dof, dof).T  # u[i, r] = d~_i^T C c_r ([force row, displacement column])
        a = np.einsum("isr,is->ir", adj, u)  # A_i^T u_i
        m = np.zeros((n, n))
        for r in range(dof):
            for s_ in range(dof):
                m += np.outer(a[:, s_], a[:, r]) * spread[r, s_]
        num = np.trace(m) ** 2
        den = float(np.sum(m * m.T))
        out[k] = float(num / den) if den > 0 else float(n - dof)
    return out

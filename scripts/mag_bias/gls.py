"""GP-GLS offset estimator prototype.

z_i = R_i y_i = F + g(p_i) + R_i b + n_i, g ~ GP(0, sf^2 exp(-d^2/2l^2)) per component,
n ~ N(0, sn^2). b and F by generalised least squares; hyperparameters by REML on a grid.
"""
import numpy as np
from scipy.linalg import cho_factor, cho_solve

def design(R):
    N = len(R)
    X = np.zeros((3, N, 6))
    for c in range(3):
        X[c, :, c] = 1.0
        X[c, :, 3:] = -R[:, c, :]   # z = R(y - b) => R y = F + g + R b ;  we use  f = R y - R b
    return X

def gls(p, R, y, l, sf, sn, planar=True, soft=False):
    """Returns b, cov, reml. Model: R_i y_i = F + g(p_i) + R_i b."""
    q = p[:, :2] if planar else p
    d2 = ((q[:, None, :] - q[None, :, :]) ** 2).sum(-1)
    K = sf**2 * np.exp(-0.5 * d2 / l**2) + sn**2 * np.eye(len(p))
    cf = cho_factor(K, lower=True)
    z = np.einsum('nij,nj->ni', R, y)
    N = len(p)
    # columns: F (3), b (3) [, E (5)]
    npar = 6 + (5 if soft else 0)
    A = np.zeros((npar, npar)); rhs = np.zeros(npar)
    Xs = []
    for c in range(3):
        X = np.zeros((N, npar))
        X[:, c] = 1.0
        X[:, 3:6] = R[:, c, :]           # + R b
        if soft:
            # R (I+E) y - R c = F + g  =>  R y = F + g - R E y + R c ; E symmetric traceless, basis
            for k, Eb in enumerate(EBASIS):
                X[:, 6 + k] = -np.einsum('nj,nj->n', R[:, c, :], y @ Eb.T)
        Xs.append(X)
        WX = cho_solve(cf, X)
        A += X.T @ WX
        rhs += WX.T @ z[:, c]
    theta = np.linalg.solve(A, rhs)
    cov = np.linalg.inv(A)
    r2 = 0.0
    for c in range(3):
        r = z[:, c] - Xs[c] @ theta
        r2 += r @ cho_solve(cf, r)
    logdet = 2 * np.log(np.diag(cf[0])).sum()
    reml = -0.5 * (r2 + 3 * logdet + np.linalg.slogdet(A)[1])
    return theta, cov, reml

EBASIS = []
for (i, j) in [(0, 1), (0, 2), (1, 2)]:
    E = np.zeros((3, 3)); E[i, j] = E[j, i] = 1; EBASIS.append(E)
EBASIS.append(np.diag([1.0, -1.0, 0.0])); EBASIS.append(np.diag([1.0, 1.0, -2.0]) / np.sqrt(3))

def fit(p, R, y, grid_l=(0.5, 1, 2, 4), grid_sf=(2, 5, 10, 20), grid_sn=(0.5, 1, 2), **kw):
    best = None
    for l in grid_l:
        for sf in grid_sf:
            for sn in grid_sn:
                th, cov, L = gls(p, R, y, l, sf, sn, **kw)
                if best is None or L > best[2]:
                    best = (th, cov, L, (l, sf, sn))
    return best

"""Full prototype of the estimator: diversity check, GP-GLS in the observed subspace, Huber IRLS."""
import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_triangular
from gls import EBASIS

def regressors(R, y, soft, yscale):
    """World-frame effect of each calibration parameter, per sample: X[n, c, k].
    Model: R y = F + g + R b - R E y   (parameters in µT: b, and E scaled by yscale)."""
    N = len(R)
    k = 3 + (5 if soft else 0)
    X = np.zeros((N, 3, k))
    X[:, :, :3] = R
    if soft:
        for j, Eb in enumerate(EBASIS):
            X[:, :, 3 + j] = -np.einsum('nij,nj->ni', R, y @ Eb.T) / yscale
    return X

def estimate(t, p, R, y, ell=1.0, sf=5.0, sn=1.0, thr=0.05, soft=False, planar=True, huber=2.0, iters=5, verbose=False):
    yscale = np.sqrt((y**2).sum(1).mean())
    X = regressors(R, y, soft, yscale)
    Xc = X - X.mean(0)
    D = np.einsum('nci,nck->ik', Xc, Xc) / len(R)
    ev, V = np.linalg.eigh(D)
    obs = ev >= thr
    if soft and not obs.all():
        if verbose: print('soft iron not supported: min eig %.4f' % ev.min())
        return estimate(t, p, R, y, ell, sf, sn, thr, False, planar, huber, iters, verbose)
    if obs.sum() < 2:
        return None
    Vo = V[:, obs]
    Xo = X @ Vo     # N,3,ko
    ko = Vo.shape[1]
    z = np.einsum('nij,nj->ni', R, y)
    q = p[:, :2] if planar else p
    d2 = ((q[:, None, :] - q[None, :, :]) ** 2).sum(-1)
    Kf = sf**2 * np.exp(-0.5 * d2 / ell**2)
    N = len(t)
    w = np.ones(N)
    for it in range(iters):
        K = Kf + np.diag(sn**2 / w)
        cf = cho_factor(K, lower=True)
        npar = 3 + ko
        A = np.zeros((npar, npar)); rhs = np.zeros(npar)
        Xs = []
        for c in range(3):
            M = np.zeros((N, npar)); M[:, c] = 1; M[:, 3:] = Xo[:, c, :]
            Xs.append(M)
            WM = cho_solve(cf, M)
            A += M.T @ WM; rhs += WM.T @ z[:, c]
        th = np.linalg.solve(A, rhs)
        # LOO standardised residuals per sample (norm over components)
        Kinv = cho_solve(cf, np.eye(N))
        dg = np.diag(Kinv)
        e2 = np.zeros(N)
        r2 = 0
        for c in range(3):
            r = z[:, c] - Xs[c] @ th
            a = Kinv @ r
            r2 += r @ a
            e2 += (a / dg) ** 2 * (dg) # squared LOO residual / LOO variance
        e = np.sqrt(e2 / 3)
        if huber is None: break
        w = np.where(e <= huber, 1.0, huber / e)
    cov = np.linalg.inv(A)
    dof = 3 * N - npar
    scale = max(1.0, r2 / dof)
    beta = th[3:]
    full = Vo @ beta
    cov_full = Vo @ cov[3:, 3:] @ Vo.T * scale
    b = full[:3]
    E = None
    if soft:
        E = sum(full[3 + j] / yscale * EBASIS[j] for j in range(5))
        # R y = F + g + R (b - E y)  with  m = (I + E) y - c  -> here b plays c? see note
    return dict(b=b, cov=cov_full[:3, :3], E=E, eig=ev, V=V, obs=obs, scale=scale, wmin=w.min(), nout=(w < 1).sum())

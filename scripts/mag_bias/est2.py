"""Prototype 2: path-length bins + within-bin homogeneity + GP-GLS over bins in blocks,
Huber IRLS, diversity check, weak directions held at 0, jackknife over blocks."""
import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_triangular
from gls import EBASIS

def regressors(R, y, soft, yscale):
    N = len(R); k = 3 + (5 if soft else 0)
    X = np.zeros((N, 3, k)); X[:, :, :3] = R
    if soft:
        for j, Eb in enumerate(EBASIS):
            X[:, :, 3 + j] = -np.einsum('nij,nj->ni', R, y @ Eb.T) / yscale
    return X

def bins_of(t, p, bin_len, bin_time):
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    ids = np.zeros(len(t), int); k = 0; s0 = s[0]; t0 = t[0]
    for i in range(1, len(t)):
        if s[i] - s0 >= bin_len or t[i] - t0 >= bin_time:
            k += 1; s0 = s[i]; t0 = t[i]
        ids[i] = k
    return ids

def estimate(t, p, R, y, ell=1.0, sf=5.0, sn=1.0, thr=0.05, thr_fit=1e-4, soft=False, planar=True, huber=2.0, iters=4,
             bin_len=0.2, bin_time=1.0, block=600, verbose=False, mask=None):
    yscale = np.sqrt((y**2).sum(1).mean())
    X = regressors(R, y, soft, yscale)
    Xc = X - X.mean(0)
    D = np.einsum('nci,nck->ik', Xc, Xc) / len(R)
    ev, V = np.linalg.eigh(D)
    obs = ev >= thr
    fitd = ev >= thr_fit
    if soft == 'partial':
        De = D[3:, 3:]; ee, Ve = np.linalg.eigh(De); oe = ee >= thr
        db, Vb0 = np.linalg.eigh(D[:3, :3]); fb = db >= thr_fit
        V = np.zeros((8, fb.sum() + oe.sum()))
        V[:3, :fb.sum()] = Vb0[:, fb]; V[3:, fb.sum():] = Ve[:, oe]
        ev = np.concatenate([db[fb], ee[oe]]); fitd = np.ones(len(ev), bool)
        obs = np.concatenate([db[fb] >= thr, np.ones(oe.sum(), bool)])
    if soft == 'full' and not obs.all():
        if verbose: print('soft iron not supported: eig', ev.round(4))
        return estimate(t, p, R, y, ell, sf, sn, thr, thr_fit, False, planar, huber, iters, bin_len, bin_time, block, verbose)
    if obs[:].sum() < 2:
        return dict(insufficient='diversity', eig=ev)
    Vo = V[:, fitd]; ko = Vo.shape[1]; npar_b = ko
    Xo = X @ Vo
    z = np.einsum('nij,nj->ni', R, y)
    ids = bins_of(t, p, bin_len, bin_time)
    nb = ids.max() + 1
    q = p[:, :2] if planar else p
    w = np.ones(len(t))       # per-sample weights (within-bin)
    wb = np.ones(nb)          # per-bin weights (GP)
    blocks = [np.arange(s, min(s + block, nb)) for s in range(0, nb, block)]
    for it in range(iters):
        A_tot = np.zeros((ko, ko)); r_tot = np.zeros(ko)
        parts = []
        # within-bin: sum_i w_i |z_i - zbar_k - (X_i - Xbar_k) beta|^2 / sn^2, weighted means
        cnt = np.bincount(ids, w, nb)
        zbar = np.stack([np.bincount(ids, w * z[:, c], nb) for c in range(3)], 1) / cnt[:, None]
        Xbar = np.zeros((nb, 3, ko))
        for c in range(3):
            for k in range(ko):
                Xbar[:, c, k] = np.bincount(ids, w * Xo[:, c, k], nb) / cnt
        dz = z - zbar[ids]; dX = Xo - Xbar[ids]
        Aw = np.einsum('n,nci,nck->ik', w, dX, dX) / sn**2
        rw = np.einsum('n,nci,nc->i', w, dX, dz) / sn**2
        # GP over bins in blocks; bin mean noise sn^2 / cnt
        qb = np.stack([np.bincount(ids, q[:, j], nb) for j in range(q.shape[1])], 1) / np.bincount(ids, None, nb)[:, None]
        blk = []
        for B in blocks:
            n = len(B)
            d2 = ((qb[B, None, :] - qb[None, B, :]) ** 2).sum(-1)
            K = sf**2 * np.exp(-0.5 * d2 / ell**2) + np.diag(sn**2 / (cnt[B] * wb[B]))
            cf = cho_factor(K, lower=True)
            npar = 3 + ko
            A = np.zeros((npar, npar)); rhs = np.zeros(npar); Ms = []
            for c in range(3):
                M = np.zeros((n, npar)); M[:, c] = 1; M[:, 3:] = Xbar[B, c, :]
                WM = cho_solve(cf, M); A += M.T @ WM; rhs += WM.T @ zbar[B, c]; Ms.append(M)
            # eliminate the block's mean field F (3)
            Ab = A[3:, 3:] - A[3:, :3] @ np.linalg.solve(A[:3, :3], A[:3, 3:])
            rb = rhs[3:] - A[3:, :3] @ np.linalg.solve(A[:3, :3], rhs[:3])
            blk.append((B, cf, Ms, A, rhs, Ab, rb))
            # (log det of K and of the block's F information, for REML)
            A_tot += Ab; r_tot += rb
        A_all = A_tot + Aw; r_all = r_tot + rw
        beta = np.linalg.solve(A_all, r_all)
        # residuals & weights
        chi2 = 0; dof = 0; logdet = 3 * (len(t) - nb) * np.log(sn**2) + np.linalg.slogdet(A_all)[1]
        ew = np.sqrt(((dz - dX @ beta) ** 2).sum(1) / 3) / sn     # within-bin standardised (approx)
        chi2 += (w * ((dz - dX @ beta) ** 2).sum(1)).sum() / sn**2; dof += 3 * (len(t) - nb)
        eb = np.zeros(nb)
        for (B, cf, Ms, A, rhs, Ab, rb) in blk:
            Fm = np.linalg.solve(A[:3, :3], rhs[:3] - A[:3, 3:] @ beta)
            th = np.concatenate([Fm, beta])
            Linv = solve_triangular(cf[0], np.eye(len(B)), lower=True)
            dg = (Linv**2).sum(0)
            e2 = np.zeros(len(B))
            for c in range(3):
                r = zbar[B, c] - Ms[c] @ th
                a = cho_solve(cf, r); chi2 += r @ a
                e2 += a**2 / dg
            eb[B] = np.sqrt(e2 / 3); dof += 3 * len(B) - 3
            logdet += 3 * 2 * np.log(np.diag(cf[0])).sum() + np.linalg.slogdet(A[:3, :3])[1]
        dof -= ko
        if huber is None: break
        w = np.where(ew <= huber, 1.0, huber / np.maximum(ew, 1e-12))
        wb = np.where(eb <= huber, 1.0, huber / np.maximum(eb, 1e-12))
    scale = max(1.0, chi2 / max(dof, 1))
    reml = -0.5 * (chi2 + logdet)
    cov = np.linalg.inv(A_all) * scale
    # jackknife over blocks
    jack = None
    if len(blk) >= 3:
        ests = [np.linalg.solve(A_all - Ab, r_all - rb) for (_, _, _, _, _, Ab, rb) in blk]
        ests = np.array(ests); n = len(ests)
        jack = Vo @ ((n - 1) / n * (ests - ests.mean(0)).T @ (ests - ests.mean(0))) @ Vo.T
    full = Vo @ beta; covf = Vo @ cov @ Vo.T
    Vw = V[:, ~obs]; weak = [(v, v @ full, np.sqrt(v @ covf @ v), None if jack is None else np.sqrt(v @ jack @ v)) for v in Vw.T]
    E = None
    if soft:
        E = sum(full[3 + j] / yscale * EBASIS[j] for j in range(5))
        full = full.copy(); full[:3] = np.linalg.solve(np.eye(3) + E, full[:3])
    db, Vb0 = np.linalg.eigh(D[:3, :3])
    Pb = sum(np.outer(v, v) for v, e_ in zip(Vb0.T, db) if e_ >= thr)
    b = Pb @ full[:3]; covf = Pb @ covf[:3, :3] @ Pb
    if jack is not None: jack = Pb @ jack[:3, :3] @ Pb
    return dict(b=b, cov=covf, jack=jack, E=E, eig=ev, V=V, obs=obs,
                scale=scale, nout=int((w < 1).sum() + (wb < 1).sum()), nbins=nb, nblocks=len(blk), soft=soft, weak=weak, reml=reml)

def estimate_reml(t, p, R, y, grid=None, **kw):
    grid = grid or [(l, sf, sn) for l in (0.5, 1, 2) for sf in (2, 5, 10, 20) for sn in (0.5, 1, 2)]
    best = None
    for l, sf, sn in grid:
        r = estimate(t, p, R, y, ell=l, sf=sf, sn=sn, huber=None, **kw)
        if 'insufficient' in r: return r
        if best is None or r['reml'] > best[0]['reml']: best = (r, (l, sf, sn))
    l, sf, sn = best[1]
    r = estimate(t, p, R, y, ell=l, sf=sf, sn=sn, **kw); r['hp'] = best[1]
    return r

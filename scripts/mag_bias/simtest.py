import numpy as np, sim, sys
from est2 import estimate
dens = float(sys.argv[1]); secs = float(sys.argv[2]); tilt = float(sys.argv[3])
orig = sim.field
def field(seed, size):
    rng = np.random.default_rng(seed)
    n = int(round(size * size / dens))
    z = np.where(rng.random(n) < 0.5, -0.3, 3.3)
    pos = np.stack([rng.uniform(0, size, n), rng.uniform(0, size, n), z], 1)
    d = rng.uniform(-1, 1, (n, 3)); d /= np.linalg.norm(d, axis=1)[:, None]
    mom = d * rng.uniform(100, 600, n)[:, None]
    bg = np.array([19.0, 2.0, -44.0])
    def at(P):
        r = P[:, None, :] - pos[None]; nr = np.linalg.norm(r, axis=2); dd = np.maximum(nr, 0.3); u = r / nr[..., None]
        return bg + ((3 * (mom[None] * u).sum(2)[..., None] * u - mom[None]) * (0.1 / dd**3)[..., None]).sum(1)
    return at
sim.field = field
rng = np.random.default_rng(11)
errs = []
for seed in range(30, 38):
    b = rng.uniform(-30, 30, 3); Ad = np.diag(1 + rng.choice([-0.05, 0.05], 3))
    t, p, R, y = sim.record(seed, b, Ad, seconds=secs, tilt=(tilt, tilt))
    r = estimate(t, p, R, y, soft="full", thr=float(sys.argv[4]) if len(sys.argv)>4 else 0.05)
    e = r['b'] - b; errs.append(np.abs(e))
    print(seed, 'err', e.round(2), 'sig', np.sqrt(np.diag(r['cov'])).round(2), 'soft', r['soft'], 'mineig %.3f' % r['eig'].min(), flush=True)
print('max', np.max(errs).round(2))

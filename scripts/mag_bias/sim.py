"""A small simulator like src/fixtures.rs: slab dipoles + Earth field, a Lissajous walk with
head sway (or large tilts), body-frame magnetometer y = A m + b + noise at 100 Hz, poses in a
random gravity frame."""
import numpy as np
from scipy.spatial.transform import Rotation

def field(seed, size):
    rng = np.random.default_rng(seed)
    n = int(round(size * size / 10))
    z = np.where(rng.random(n) < 0.5, -0.3, 3.3)
    pos = np.stack([rng.uniform(0, size, n), rng.uniform(0, size, n), z], 1)
    d = rng.uniform(-1, 1, (n, 3)); d /= np.linalg.norm(d, axis=1)[:, None]
    mom = d * rng.uniform(100, 600, n)[:, None]
    bg = np.array([19.0, 2.0, -44.0])
    def at(P):
        r = P[:, None, :] - pos[None]
        nr = np.linalg.norm(r, axis=2); dd = np.maximum(nr, 0.3)
        u = r / nr[..., None]
        f = (3 * (mom[None] * u).sum(2)[..., None] * u - mom[None]) * (0.1 / dd**3)[..., None]
        return bg + f.sum(1)
    return at

def walk(seed, size, seconds, rate, tilt=(0.15, 0.1), yaw_sway=0.3, straight=False, speed=1.2):
    rng = np.random.default_rng(seed ^ 0x5eed)
    p1, p2, p3 = rng.uniform(0, 2 * np.pi, 3)
    amp = size * 0.35; c = size / 2
    u = np.linspace(0, 2 * np.pi, 20001)
    if straight:
        pts = np.stack([u / (2 * np.pi) * size * 3, np.full_like(u, c), 1.2 + 0 * u], 1)
    else:
        pts = np.stack([c + amp * np.sin(u + p1) + 0.1 * amp * np.sin(3 * u + p3), c + amp * np.sin(2 * u + p2), 1.2 + 0.03 * np.sin(5 * u)], 1)
    arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    t = np.arange(int(seconds * rate)) / rate
    s = (speed * t) % arc[-1]
    P = np.stack([np.interp(s, arc, pts[:, j]) for j in range(3)], 1)
    Pa = np.stack([np.interp((s + 0.3) % arc[-1], arc, pts[:, j]) for j in range(3)], 1)
    heading = np.arctan2(Pa[:, 1] - P[:, 1], Pa[:, 0] - P[:, 0])
    yaw = heading + yaw_sway * np.sin(0.7 * t)
    pitch = tilt[0] * np.sin(1.3 * t + 0.4)
    roll = tilt[1] * np.sin(1.9 * t + 1.0)
    R = Rotation.from_euler('ZYX', np.stack([yaw, pitch, roll], 1)).as_matrix()
    return t, P, R

def record(seed, b, A=np.eye(3), size=20, seconds=60, tilt=(0.15, 0.1), noise=0.4, straight=False, yaw_sway=0.3):
    at = field(seed, size)
    t, P, R = walk(seed, size, seconds, 100.0, tilt, yaw_sway, straight)
    F = at(P)
    m = np.einsum('nji,nj->ni', R, F)
    rng = np.random.default_rng(seed + 99)
    y = m @ A.T + b + rng.normal(0, noise, m.shape)
    yaw = rng.uniform(-np.pi, np.pi); Q = Rotation.from_euler('z', yaw).as_matrix()
    return t, P @ Q.T + rng.uniform(-30, 30, 3), np.einsum('ij,njk->nik', Q, R), y

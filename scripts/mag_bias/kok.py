"""Load the Kok & Solin (2024) walks with the README's conventions."""
import numpy as np, scipy.io as sio
from scipy.spatial.transform import Rotation

DATA = '/work/shared/data/kok2024'
REF = {'eight': (-13.5, -0.9, 1.2), 'square': (2.8, 0.8, -4.0), 'library': (-0.4, 0.6, -2.0)}

def load(walk):
    d = sio.loadmat(f'{DATA}/{walk}.mat')
    t = d['t'].ravel()
    m = d['m']
    mb = np.stack([-m[:, 1], m[:, 0], m[:, 2]], 1)
    q = d['quat']  # w x y z
    R = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    p = np.vstack([np.zeros(3), np.cumsum(d['dPos'], 0)])
    return t, p, R, mb

def random_frame(p, R, seed):
    """The poses in a random gravity frame (yaw + origin), as odometry would give."""
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-np.pi, np.pi)
    Q = Rotation.from_euler('z', yaw).as_matrix()
    return p @ Q.T + rng.uniform(-50, 50, 3), np.einsum('ij,njk->nik', Q, R)

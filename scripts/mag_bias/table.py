"""Per-walk table of the prototype on the contract files in tests/data/kok2024 (survey =
mapping/gt.tum + mapping/mag_raw.csv, query = odo.tum + mag_raw.csv, and the query's halves),
and on each whole walk from the .mat (odometry in a random gravity frame), against the
README's reference offsets (b = -reference). Usage: python3 table.py [DATA_DIR]"""
import sys, numpy as np
from scipy.spatial.transform import Rotation
from kok import load, random_frame, REF
from est2 import estimate

root = sys.argv[1] if len(sys.argv) > 1 else '../../tests/data/kok2024'

def read(tum, mag):
    a = np.loadtxt(tum); m = np.loadtxt(mag, delimiter=',', skiprows=1)
    assert np.allclose(a[:, 0], m[:, 0])
    return a[:, 0], a[:, 1:4], Rotation.from_quat(a[:, 4:8]).as_matrix(), m[:, 1:4]

print('| walk | part | samples | b_x | b_y | b_z | err x | err z | σ x | σ z |')
print('| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |')
for w in REF:
    ref = -np.array(REF[w])
    t, p, R, y = read(f'{root}/{w}/odo.tum', f'{root}/{w}/mag_raw.csv')
    h = t[0] + (t[-1] - t[0]) / 2
    parts = [('survey',) + read(f'{root}/{w}/mapping/gt.tum', f'{root}/{w}/mapping/mag_raw.csv'),
             ('query', t, p, R, y),
             ('query 1st half', t[t < h], p[t < h], R[t < h], y[t < h]),
             ('query 2nd half', t[t >= h], p[t >= h], R[t >= h], y[t >= h])]
    tw, pw, Rw, yw = load(w); pw, Rw = random_frame(pw, Rw, 3)
    parts.append(('whole (.mat, 3-D)', tw, pw, Rw, yw))
    for name, tt, pp, RR, yy in parts:
        r = estimate(tt, pp, RR, yy, planar=False)
        if 'insufficient' in r:
            print(f'| {w} | {name} | {len(tt)} | insufficient |'); continue
        b = r['b']; e = b - ref; s = np.sqrt(np.diag(r['cov']))
        print(f'| {w} | {name} | {len(tt)} | {b[0]:.2f} | {b[1]:.2f} | {b[2]:.2f} | {e[0]:+.2f} | {e[2]:+.2f} | {s[0]:.2f} | {s[2]:.2f} |')

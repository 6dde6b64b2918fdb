"""Writes each walk as the contract's files (odo.tum in a random gravity frame, mag_raw.csv:
the body-frame magnetometer as published) into DIR/<walk>/, to check the Rust estimator
before the kok branch's converted files exist. Usage: python3 to_files.py DIR"""
import sys, os, numpy as np
from scipy.spatial.transform import Rotation
from kok import load, random_frame, REF

out = sys.argv[1]
for k, w in enumerate(REF):
    t, p, R, mb = load(w)
    p, R = random_frame(p, R, 100 + k)
    os.makedirs(f'{out}/{w}', exist_ok=True)
    q = Rotation.from_matrix(R).as_quat()  # x y z w
    with open(f'{out}/{w}/odo.tum', 'w') as f:
        for i in range(len(t)):
            f.write('%.6f %.6f %.6f %.6f %.9f %.9f %.9f %.9f\n' % (t[i], *p[i], *q[i]))
    with open(f'{out}/{w}/mag_raw.csv', 'w') as f:
        f.write('t,mx,my,mz\n')
        for i in range(len(t)):
            f.write('%.6f,%.6f,%.6f,%.6f\n' % (t[i], *mb[i]))

#!/usr/bin/env python3
"""Compare confidence-model input sets on `maght calibrate` windows.csv files.

Fits a ridge logistic regression (as src/confidence/calibration.rs does) on
the windows that are not held out, picks the lowest threshold at which every
fitting group reaches the precision goal, and prints recall/precision of each
held-out group at that threshold: the transfer from the fitting groups to
groups (scenes, conditions, real walks) the fit never saw. Usage:
    compare_inputs.py [--fit REGEX] [--check REGEX] WINDOWS.csv [WINDOWS.csv ...]
REGEX selects groups by name (default: all); fitting uses groups that are
not held out, checking uses held-out groups.
"""
import argparse, csv, re
import numpy as np

def f(r, k):
    return float(r[k])

def v1(r):
    rms = max(f(r, 'residual_rms'), 0.5)
    return [f(r, 'agreement'), np.clip(np.log(max(f(r, 'variation'), .5) / rms), -3, 5) / 2,
            f(r, 'inlier_fraction'), min(f(r, 'residual_rms'), 20) / 10, f(r, 'coverage'),
            min(f(r, 'cluster_per_sample'), 40) / 10, min(f(r, 'runner_up_ratio'), 1),
            np.clip(f(r, 'log_votes_per_sample'), -5, 10) / 5]

def v2(r):
    rms = max(f(r, 'residual_rms'), 0.1)
    return [f(r, 'agreement'), np.clip(np.log(max(f(r, 'variation'), .1) / rms), -3, 5) / 2,
            f(r, 'relative_inliers'), f(r, 'coverage'),
            min(f(r, 'cluster_per_sample'), 40) / 10, min(f(r, 'runner_up_ratio'), 1)]

def fit(X, y, l2=1.0):
    X = np.hstack([np.ones((len(X), 1)), X])
    b = np.zeros(X.shape[1])
    for _ in range(50):
        p = 1 / (1 + np.exp(-X @ b))
        w = np.maximum(p * (1 - p), 1e-9)
        H = (X.T * w) @ X + l2 * np.diag([0] + [1] * (X.shape[1] - 1))
        g = X.T @ (y - p) - l2 * np.r_[0, b[1:]]
        s = np.linalg.solve(H, g)
        b += s
        if np.linalg.norm(s) < 1e-9:
            break
    return b

ap = argparse.ArgumentParser()
ap.add_argument('--fit', default='.')
ap.add_argument('--check', default='.')
ap.add_argument('files', nargs='+')
args = ap.parse_args()
rows = [r for path in args.files for r in csv.DictReader(open(path))]
for name, feat in [('v1 (8 inputs, µT and totals)', v1), ('v2 (6 scale-free inputs)', v2)]:
    fitrows = [r for r in rows if r['held_out'] == 'false' and re.search(args.fit, r['group'])]
    X = np.array([feat(r) for r in fitrows]); y = np.array([r['correct'] == 'true' for r in fitrows], float)
    b = fit(X, y)
    prob = lambda r: 1 / (1 + np.exp(-(b[0] + np.dot(b[1:], feat(r)))))
    groups = sorted({(r['group'], r['mode']) for r in fitrows})
    thr = 0.0
    for t in np.arange(0, 1, 0.01):
        ok = True
        for g in groups:
            R = [r for r in fitrows if (r['group'], r['mode']) == g and prob(r) >= t]
            if g[1] == 'unmapped':
                continue
            if R and sum(r['correct'] == 'true' for r in R) / len(R) < 0.95:
                ok = False
        if ok:
            thr = t
            break
    print(f'== {name}: weights {np.round(b, 2)}, threshold {thr:.2f}')
    for g in sorted({(r['group'], r['mode']) for r in rows
                     if r['held_out'] == 'true' and re.search(args.check, r['group'])}):
        R = [r for r in rows if (r['group'], r['mode']) == g and r['held_out'] == 'true']
        found = [r for r in R if prob(r) >= thr]
        c = sum(r['correct'] == 'true' for r in found)
        inside = max(1, len([r for r in R if r['inside'] == 'true']))
        allc = sum(r['correct'] == 'true' for r in R)
        print(f'| {g[0]} | {g[1]} | {len(R)} | {len(found)} | {c} | {c / max(1, len(found)):.3f} | {c / max(1, allc):.3f} |')

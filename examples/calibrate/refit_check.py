"""Would a refitted surface have re-aimed better? A look back at a calibration's store.

Fits the Box-Behnken stage's quadratic (in the coded significant factors) to the Box-Behnken runs
alone and to those runs plus every round-0 verification replicate, then predicts the mean measured
at each later round's point with both. Usage (needs h5py and numpy):

    python3 examples/calibrate/refit_check.py data/calibration/repose/runs.h5

Assumes the stored factor columns are (restitution, then the three Box-Behnken factors), as in
examples/calibrate/repose.toml's chain.
"""
import sys

import h5py
import numpy as np

f = h5py.File(sys.argv[1], "r")
bbd_x, bbd_y = f["bbd"]["inputs"][:], f["bbd"]["response"][:]
lo, hi = bbd_x[:, 1:4].min(0), bbd_x[:, 1:4].max(0)


def design(points):
    c = (points[:, 1:4] - (lo + hi) / 2) / ((hi - lo) / 2)
    cols = [np.ones(len(c))] + [c[:, i] for i in range(3)]
    cols += [c[:, i] * c[:, j] for i in range(3) for j in range(i + 1, 3)] + [c[:, i] ** 2 for i in range(3)]
    return np.array(cols).T


def fit(points, y):
    return np.linalg.lstsq(design(points), y, rcond=None)[0]


def by_point(points, y):
    out = {}
    for p, v in zip(map(tuple, points), y):
        out.setdefault(p, []).append(v)
    return out


first = fit(bbd_x, bbd_y)
v0x, v0y = f["verify"]["inputs"][:], f["verify"]["response"][:]
refit = fit(np.vstack([bbd_x, v0x]), np.concatenate([bbd_y, v0y]))
errors = {"Box-Behnken": [], "refitted": []}
print("round     Box-Behnken  refitted  measured (95 % half-width, n)")
for stage in sorted(k for k in f.keys() if k.startswith("verify-")):
    for p, v in by_point(f[stage]["inputs"][:], f[stage]["response"][:]).items():
        x = design(np.array([p]))
        a, b, m = float((x @ first)[0]), float((x @ refit)[0]), float(np.mean(v))
        h = 1.98 * np.std(v, ddof=1) / np.sqrt(len(v))
        errors["Box-Behnken"].append(a - m)
        errors["refitted"].append(b - m)
        print(f"{stage:9} {a:11.3f} {b:9.3f}  {m:8.3f} (±{h:.2f}, {len(v)})")
for name, e in errors.items():
    e = np.array(e)
    print(f"{name}: rms {np.sqrt(np.mean(e ** 2)):.3f}, mean {np.mean(e):+.3f} over {len(e)} points")

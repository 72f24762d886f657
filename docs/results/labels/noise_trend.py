"""Epsilon of a paper-preset dataset's variations against their rotation from the nominal pose.

    python docs/results/labels/noise_trend.py DATASET_DIR HAND [--n-pose 1280]

For each grasp family (one shard per object in the paper preset): the mean eps of the
joint-noise variations (they keep the nominal pose), of the pose variations by quartile
of their rotation angle away from the nominal pose, and the Spearman correlation of eps
with that angle. The nominal pose is the pose of the joint variations; a family without
them (the PR2) uses the chordal mean of its pose variations' rotations (the noise has
zero mean). Reads only ``T_object_hand``, ``variation`` and ``eps``.
"""

from __future__ import annotations

import argparse
import glob
import warnings
from pathlib import Path

import h5py
import numpy as np
from scipy.stats import spearmanr


def family_row(T, v, e, n_pose):
    pose = v < n_pose
    if (~pose).any():
        R0 = T[~pose][0][:3, :3]
    else:
        U, _, Vt = np.linalg.svd(T[pose][:, :3, :3].mean(axis=0))
        R0 = U @ Vt
    D = R0.T @ T[pose][:, :3, :3]
    ang = np.arccos(np.clip((np.trace(D, axis1=1, axis2=2) - 1) / 2, -1, 1))
    ep = e[pose]
    b = np.digitize(ang, np.quantile(ang, [0.25, 0.5, 0.75]))
    rho = spearmanr(ang, ep)[0] if ep.std() > 0 else np.nan
    joint = e[~pose].mean() if (~pose).any() else np.nan
    return [ep.mean(), joint, *[ep[b == i].mean() for i in range(4)], rho]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("hand")
    ap.add_argument("--n-pose", type=int, default=1280, help="pose variations per family")
    a = ap.parse_args(argv)
    rows = []
    for fn in sorted(glob.glob(str(Path(a.dataset) / "shards" / f"*-{a.hand}__*.h5"))):
        with h5py.File(fn, "r") as f:
            T, v, e = f["T_object_hand"][:], f["variation"][:], f["eps"][:]
        rows.append((Path(fn).name.split("__")[1], family_row(T, v, e, a.n_pose)))
    head = ["pose", "joint", "q1", "q2", "q3", "q4", "rho"]
    print(f"{'family':18s} " + " ".join(f"{h:>7s}" for h in head))
    for name, r in rows:
        print(f"{name:18s} " + " ".join(f"{x:7.4f}" for x in r))
    m = np.array([r for _, r in rows], dtype=float)
    with warnings.catch_warnings():  # a column of NaN (no joint variations)
        warnings.simplefilter("ignore", RuntimeWarning)
        print(f"{'mean':18s} " + " ".join(f"{x:7.4f}" for x in np.nanmean(m, axis=0)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

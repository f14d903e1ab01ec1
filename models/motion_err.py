#!/usr/bin/env python3
"""Frame-to-frame motion errors of a trajectory against ground truth.

usage: python3 models/motion_err.py EST_POSES.txt GT_POSES.txt

Both files are KITTI pose files (camera-to-world, one 3x4 row per frame).
For each frame pair it compares the relative motion P_i^-1 P_{i+1}:
the translation's length (after one global scale, the median of
|t_gt| / |t_est|), the angle between the translation directions, and the
pitch, roll and yaw errors in degrees. The figures in docs/training.md
("Mirror-averaged pose", "Where the street's depth error is") come from
this script on `dpvo run` outputs.
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from turn_yaw import load  # noqa: E402  (the KITTI pose-file reader)


def angles(r):
    """Yaw (about y), pitch (about x) and roll (about z) of a rotation, degrees."""
    yaw = np.degrees(np.arctan2(r[0, 2], r[2, 2]))
    pitch = np.degrees(np.arctan2(-r[1, 2], r[2, 2]))
    roll = np.degrees(np.arctan2(r[1, 0], r[1, 1]))
    return yaw, pitch, roll


def main():
    est, gt = load(sys.argv[1]), load(sys.argv[2])
    n = min(len(est), len(gt))
    te, tg, err = [], [], []
    for i in range(n - 1):
        e = np.linalg.inv(est[i]) @ est[i + 1]
        g = np.linalg.inv(gt[i]) @ gt[i + 1]
        te.append(e[:3, 3])
        tg.append(g[:3, 3])
        err.append(np.subtract(angles(e[:3, :3]), angles(g[:3, :3])))
    te, tg, err = np.array(te), np.array(tg), np.array(err)
    ne, ng = np.linalg.norm(te, axis=1), np.linalg.norm(tg, axis=1)
    scale = np.median(ng / np.maximum(ne, 1e-12))
    ratio = ne * scale / np.maximum(ng, 1e-12)
    cos = np.sum(te * tg, axis=1) / np.maximum(ne * ng, 1e-12)
    direction = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    print(f"frames {n}, scale (median |t_gt| / |t_est|) {scale:.3f}")
    print(f"speed ratio after scaling: p10 {np.percentile(ratio, 10):.2f}, p90 {np.percentile(ratio, 90):.2f}, "
          f"coefficient of variation {np.std(ratio) / np.mean(ratio):.3f} (ground-truth speed {np.std(ng) / np.mean(ng):.3f})")
    print(f"translation direction error: mean {direction.mean():.2f} deg, p90 {np.percentile(direction, 90):.2f} deg")
    for k, name in enumerate(["yaw", "pitch", "roll"]):
        print(f"{name} error: mean {err[:, k].mean():+.3f} deg, mean |.| {np.abs(err[:, k]).mean():.3f} deg")


if __name__ == "__main__":
    main()

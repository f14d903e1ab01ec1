#!/usr/bin/env python3
"""Predicted against ground-truth yaw per frame, in turns and on straights.

usage: python3 models/turn_yaw.py ESTIMATED_POSES GROUND_TRUTH_POSES [--turn-deg 2]

Both files are KITTI pose files (12 numbers a line, camera-to-world). For each
frame pair the relative motion M_k = P_k^-1 P_{k+1} gives a yaw (rotation about
the camera's y axis, degrees). A frame is in a turn when its ground-truth |yaw|
exceeds --turn-deg. Prints the share of the true heading change that happens
in turns; for turns, the mean predicted yaw times the sign of the true yaw
against the mean true |yaw|; the mean predicted |yaw| and the mean signed yaw
on straights (a bias there turns the whole trajectory); the heading change
over the sequence; and the correlation of predicted with true yaw. Needs numpy.
"""
import argparse

import numpy as np


def load(path):
    rows = np.loadtxt(path).reshape(-1, 3, 4)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = rows
    return poses


def yaws_deg(poses):
    rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    return np.degrees(np.arctan2(rel[:, 0, 2], rel[:, 2, 2]))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("estimated")
    ap.add_argument("ground_truth")
    ap.add_argument("--turn-deg", type=float, default=2.0)
    a = ap.parse_args()
    est, gt = load(a.estimated), load(a.ground_truth)
    n = min(len(est), len(gt))
    if n < 3:
        raise SystemExit(f"{a.estimated}, {a.ground_truth}: need at least 3 common poses, have {n}")
    yp, yg = yaws_deg(est[:n]), yaws_deg(gt[:n])
    turn = np.abs(yg) > a.turn_deg
    print(f"frames {n}, turn frames {turn.sum()} (|true yaw| > {a.turn_deg}°)")
    print(f"share of the true heading change in turns: {np.abs(yg[turn]).sum() / max(np.abs(yg).sum(), 1e-12):.2f}")
    if turn.any():
        print(f"turns: predicted yaw × sign(true) {np.mean(yp[turn] * np.sign(yg[turn])):.3f}°, true |yaw| {np.mean(np.abs(yg[turn])):.2f}°")
    if (~turn).any():
        print(f"straights: predicted |yaw| {np.mean(np.abs(yp[~turn])):.3f}°, true |yaw| {np.mean(np.abs(yg[~turn])):.3f}°")
        print(f"straights: predicted mean signed yaw {np.mean(yp[~turn]):.3f}°, true {np.mean(yg[~turn]):.3f}°")
    print(f"heading change over the sequence (sum of yaw): predicted {yp.sum():.1f}°, true {yg.sum():.1f}°")
    print(f"correlation of predicted with true yaw: {np.corrcoef(yp, yg)[0, 1]:.2f}")


if __name__ == "__main__":
    main()

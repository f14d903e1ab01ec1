"""Frame-to-frame scale of a run's translation: python3 bench/step_scale.py GT_POSES RUN...

For every step k → k+1 of `dpvo run`'s RUN/poses.txt against the ground truth
GT_POSES (both KITTI pose files, camera-to-world 3x4 rows), the step's scale is
|c_est(k+1) − c_est(k)| / |c_gt(k+1) − c_gt(k)|, c the camera centre. Prints,
per run, the scale's coefficient of variation over the run and the mean |log|
change from one step to the next, both in %, beside the ground truth's own mean
|log| change of step length (how much the camera's speed really changes). The
segment errors and the 10 m scale spread of `dpvo run` average these steps;
this shows how fast the scale wanders underneath (compare
`bench/depth_scale.py` for DepthNet's). Needs `pip install numpy`.
"""
import os
import sys

import numpy as np


def centres(path):
    rows = np.loadtxt(path, ndmin=2)
    if rows.shape[1] != 12:
        sys.exit(f"{path}: {rows.shape[1]} values a line, a KITTI pose file has 12")
    return rows.reshape(-1, 3, 4)[:, :, 3]


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    gt = centres(sys.argv[1])
    true_steps = np.linalg.norm(np.diff(gt, axis=0), axis=1)
    for run in sys.argv[2:]:
        est = centres(os.path.join(run, "poses.txt"))
        if len(est) != len(gt):
            sys.exit(f"{run}/poses.txt: {len(est)} poses, {sys.argv[1]} has {len(gt)}")
        steps = np.linalg.norm(np.diff(est, axis=0), axis=1)
        keep = (true_steps > 1e-6) & (steps > 1e-9)
        s, t = steps[keep] / true_steps[keep], true_steps[keep]
        wander = np.abs(np.diff(np.log(s))).mean()
        speed = np.abs(np.diff(np.log(t))).mean()
        print(
            f"{run}: {len(s)} steps, scale CV {100 * s.std() / s.mean():.1f} %, "
            f"frame-to-frame {100 * wander:.1f} % (true speed {100 * speed:.1f} %)"
        )


if __name__ == "__main__":
    main()
